"""Fit time and peak memory against dataset size, beside the paper's program written plainly,
and against the dimension of the states.

    python bench/fit_scaling.py [--sizes 500 2000 10000 50000] [--baseline-timeout 60]
                                [--dims 3 4 6 8]

By dimension: the arm scenario (``casl.arm_dataset``: about 1.7k samples of an end-effector
reaching round a ball in 3-D) and the same runs with more coordinates (``dim``), fitted with
``casl fit``'s defaults; targets 3-D <= 1 s and 6-D <= 5 s, said MET or NOT MET.

Every size runs in a fresh process so that peak memory (ru_maxrss, which counts the solver's own
allocations too) belongs to that fit alone. The baseline puts one RBF centre on every sample and
writes the program in cvxpy as the paper states it (``||h||^2 + C sum xi`` with the RKHS norm of
``h``, a free bias, a constraint and a slack per sample), solved with Clarabel; it runs wherever it
finishes within the timeout.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import time

import numpy as np


def _dataset(samples: int, seed: int = 0):
    import casl

    # More runs and a finer sample period, so size grows in both directions a user would grow it.
    runs = int(np.clip(round(14 * np.sqrt(samples / 500)), 14, 50))
    n_failure = runs * 3 // 7
    base = casl.paper_dataset(n_success=runs - n_failure, n_failure=n_failure, seed=seed)
    dt = casl.PaperScenario().dt * base_samples(base) / samples
    return casl.paper_dataset(
        n_success=runs - n_failure,
        n_failure=n_failure,
        seed=seed,
        scenario=casl.PaperScenario(dt=dt),
    )


def base_samples(dataset) -> int:
    return sum(len(d) for d in dataset.demonstrations)


def _ours(samples: int, queue) -> None:
    import casl
    from casl.assessment.metrics import evaluate_fit

    ds = _dataset(samples)
    t0 = time.perf_counter()
    result = casl.fit(ds)
    total = time.perf_counter() - t0
    peak_mb = (
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    )  # before the metrics' own grids
    sc = casl.PaperScenario()
    m = evaluate_fit(result, ds, sc.clearance, bounds=sc.bounds)
    queue.put(
        {
            "samples": result.n_samples,
            "centers": result.n_centers,
            "rows": result.n_constraints,
            "build": result.build_time,
            "solve": result.solve_time,
            "total": total,
            "status": result.status,
            "peak_mb": peak_mb,
            "iou": m["iou"],
            "contacts": m["contacts_blamed"],
        }
    )


def _naive(samples: int, queue) -> None:
    import cvxpy as cp

    import casl
    from casl.core.kernel import rbf_directional, rbf_features, suggest_sigma

    ds = _dataset(samples)
    dyn = ds.dynamics_model()
    t0 = time.perf_counter()
    p = np.concatenate([dyn.barrier_point(d.states) for d in ds.demonstrations])
    label = np.concatenate([[d.label] * len(d) for d in ds.demonstrations])
    reward = np.concatenate([[d.reward] * len(d) for d in ds.demonstrations])
    vel = np.concatenate([dyn.barrier_velocity(d.states, d.controls) for d in ds.demonstrations])
    sigma = suggest_sigma(p)
    cfg = casl.FitConfig()
    K = rbf_features(p, p, sigma)
    theta, b = cp.Variable(len(p)), cp.Variable()
    fail, safe = label == "failure", label != "failure"
    semi = label == "semisafe"
    xi = cp.Variable(int(fail.sum()), nonneg=True)
    lie = rbf_directional(p[semi], vel[semi], p, sigma) + cfg.alpha * K[semi]
    constraints = [K[safe] @ theta + b >= reward[safe], K[fail] @ theta + b <= reward[fail] + xi]
    if semi.any():
        constraints.append(lie @ theta + cfg.alpha * b >= cfg.gamma_dyn)
    # The same squared RKHS norm as ours; psd_wrap spares cvxpy the eigen-check that fails on K.
    objective = cp.quad_form(theta, cp.psd_wrap(K)) + cfg.C * cp.sum(xi)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    t1 = time.perf_counter()
    try:
        problem.solve(solver=cp.CLARABEL)
        status = str(problem.status)
    except cp.error.SolverError as exc:
        status = f"solver error: {str(exc)[:40]}"
    queue.put(
        {
            "total": time.perf_counter() - t0,
            "build": t1 - t0,
            "status": status,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }
    )


DIM_TARGETS = {3: 1.0, 6: 5.0}  # [s] the fit of about 1.7k samples (issue 28)


def _by_dim(dim: int, queue) -> None:
    import casl

    ds = casl.arm_dataset(seed=0, dim=dim)
    t0 = time.perf_counter()
    result = casl.fit(ds)
    total = time.perf_counter() - t0
    queue.put(
        {
            "samples": result.n_samples,
            "centers": result.n_centers,
            "build": result.build_time,
            "solve": result.solve_time,
            "total": total,
            "status": result.status,
            "missed": len(result.contacts_missed),
            "solves": result.model.info["fit"]["solves"],
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }
    )


def by_dimension(dims: list[int]) -> None:
    header = (
        f"{'dim':>3} {'samples':>8} {'centres':>7} {'solves':>6} {'build s':>8} {'solve s':>8} "
        f"{'total s':>8} {'peak MB':>8} {'missed':>6} {'status':>8}  target"
    )
    print(header)
    print("-" * len(header))
    for dim in dims:
        r = _run(_by_dim, dim, 600)
        if r is None:
            print(f"{dim:>3} fit did not finish in 600 s")
            continue
        target = DIM_TARGETS.get(dim)
        said = ""
        if target is not None:
            said = f"<= {target:g} s: " + ("MET" if r["total"] <= target else "NOT MET")
        print(
            f"{dim:>3} {r['samples']:>8} {r['centers']:>7} {r['solves']:>6} {r['build']:8.3f} "
            f"{r['solve']:8.3f} {r['total']:8.3f} {r['peak_mb']:8.0f} {r['missed']:>6} "
            f"{r['status'][:8]:>8}  {said}"
        )


def _run(target, samples: int, timeout: float):
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(samples, queue))
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return None
    return queue.get() if not queue.empty() else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 10000, 50000])
    parser.add_argument("--baseline-timeout", type=float, default=60.0)
    parser.add_argument("--dims", type=int, nargs="*", default=[3, 4, 6, 8])
    args = parser.parse_args()
    if args.dims:
        by_dimension(args.dims)
        print()
    header = (
        f"{'samples':>8} {'centres':>7} {'rows':>6} {'build s':>8} {'solve s':>8} {'total s':>8} "
        f"{'peak MB':>8} {'IoU':>5} {'status':>8} | {'naive s':>8} {'naive MB':>8} {'naive status':>16} {'speed-up':>8}"
    )
    print(header)
    print("-" * len(header))
    for size in args.sizes:
        ours = _run(_ours, size, 600)
        naive = _run(_naive, size, args.baseline_timeout)
        if ours is None:
            print(f"{size:>8} fit did not finish")
            continue
        if naive is None:
            naive_cols = f"{'> ' + str(int(args.baseline_timeout)):>8} {'':>8} {'timed out':>16} {'> ' + format(args.baseline_timeout / ours['total'], '.0f') + 'x':>8}"
        else:
            naive_cols = f"{naive['total']:8.2f} {naive['peak_mb']:8.0f} {naive['status'][:16]:>16} {naive['total'] / ours['total']:7.0f}x"
        print(
            f"{ours['samples']:>8} {ours['centers']:>7} {ours['rows']:>6} {ours['build']:8.3f} {ours['solve']:8.3f} "
            f"{ours['total']:8.3f} {ours['peak_mb']:8.0f} {ours['iou']:5.2f} {ours['status'][:8]:>8} | {naive_cols}"
        )


if __name__ == "__main__":
    main()
