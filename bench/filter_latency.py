"""Safety-filter step latency beside a cvxpy QP per step, and the closed-loop evaluation per world.

    python bench/filter_latency.py [--centres 100 400 1600] [--steps 20000] [--baseline-steps 1000]
                                   [--worlds paper doorway cluttered] [--runs 48] [--episodes 100]
                                   [--json OUT.json]

Latency: one step is ``SafetyFilter.filter(x, u_nominal)`` for one unicycle state: ``h`` and
``grad h`` at the look-ahead point, the barrier row, and the exact solve. Models: RBF centres on a
square lattice over the 8 m paper room (spacing = sigma), random weights, so every step evaluates
every centre, as a fitted model does. States are uniform over the room and commands uniform over
the input box, so roughly half the steps have an active constraint. The baseline, timed in the same
run on the same steps, computes the same ``h``, ``grad h`` and barrier row with numpy and solves
the same QP with cvxpy + Clarabel, built once with ``cp.Parameter`` and re-solved every step (the
fair way to use cvxpy in a loop; the ratio is against this one), and, for reference, written out
and solved afresh every step. Each step is timed on its own with ``perf_counter``.

Evaluation: for each world, :func:`casl.drivers.scripted_dataset` (all four styles, crashes
included), a fit with the world's recommended ``fit`` overrides, then :func:`casl.evaluation.evaluate`
(the reckless driver, with and without the filter at its defaults).

Targets (issue 3): p99 <= 100 us at 400 centres and >= 100x faster than the cvxpy baseline; on
``paper`` and ``doorway`` the reckless driver collides in >= 50 % of episodes without the filter,
in none with it, and reaches the goal in >= 90 % with it.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import cvxpy as cp
import numpy as np

from casl.drivers import scripted_dataset
from casl.dynamics import Unicycle
from casl.evaluation import evaluate
from casl.filter import SafetyFilter
from casl.learner import FitConfig, fit
from casl.model import SafetyModel
from casl.world import World


def lattice_model(n_centres: int, *, side: float = 8.0, seed: int = 0) -> SafetyModel:
    k = round(math.sqrt(n_centres))
    spacing = side / k
    g = (np.arange(k) + 0.5) * spacing
    centres = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    theta = np.random.default_rng(seed).normal(0.0, 1.0, len(centres))
    return SafetyModel(
        sigma=spacing, centers=centres, theta=theta, bias=0.1, dynamics="unicycle", dynamics_params={"lookahead": 0.3}
    )


class CvxpyFilter:
    """The same QP through cvxpy + Clarabel, parametrised once and re-solved each step."""

    def __init__(self, model: SafetyModel, dynamics: Unicycle, alpha: float = 1.0):
        self.model, self.dynamics, self.alpha = model, dynamics, alpha
        self.c = cp.Parameter(2)
        self.d = cp.Parameter()
        self.un = cp.Parameter(2)
        self.u = cp.Variable(2)
        constraints = [self.c @ self.u >= self.d, self.u >= dynamics.u_min, self.u <= dynamics.u_max]
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(self.u - self.un)), constraints)

    def filter(self, x: np.ndarray, u_nominal: np.ndarray) -> np.ndarray:
        p = self.dynamics.barrier_point(x)
        a, b = self.dynamics.barrier_rates(x)
        h, grad = self.model.h_and_grad(p)
        self.c.value = grad @ b
        self.d.value = -self.alpha * h - float(grad @ a)
        self.un.value = u_nominal
        self.problem.solve(solver=cp.CLARABEL)
        return self.u.value


class CvxpyRebuiltFilter(CvxpyFilter):
    """The same QP written out and solved afresh every step (cvxpy as most examples use it)."""

    def filter(self, x: np.ndarray, u_nominal: np.ndarray) -> np.ndarray:
        p = self.dynamics.barrier_point(x)
        a, b = self.dynamics.barrier_rates(x)
        h, grad = self.model.h_and_grad(p)
        u = cp.Variable(2)
        constraints = [(grad @ b) @ u >= -self.alpha * h - float(grad @ a), u >= self.dynamics.u_min, u <= self.dynamics.u_max]
        problem = cp.Problem(cp.Minimize(cp.sum_squares(u - u_nominal)), constraints)
        problem.solve(solver=cp.CLARABEL)
        return u.value


def time_steps(fn, xs, us) -> np.ndarray:
    out = np.empty(len(xs))
    clock = time.perf_counter
    for i in range(len(xs)):
        t0 = clock()
        fn(xs[i], us[i])
        out[i] = clock() - t0
    return out * 1e6


def latency(centres: list[int], steps: int, baseline_steps: int) -> list[dict]:
    dyn = Unicycle()
    rng = np.random.default_rng(0)
    xs = rng.uniform([0.0, 0.0, -math.pi], [8.0, 8.0, math.pi], (steps, 3))
    us = rng.uniform(dyn.u_min, dyn.u_max, (steps, 2))
    rows = []
    for n in centres:
        model = lattice_model(n)
        ours = SafetyFilter(model, dyn)
        reference = CvxpyFilter(model, dyn)
        rebuilt = CvxpyRebuiltFilter(model, dyn)
        time_steps(ours.filter, xs[:500], us[:500])  # warm-up
        time_steps(reference.filter, xs[:20], us[:20])
        time_steps(rebuilt.filter, xs[:5], us[:5])
        t_ours = time_steps(ours.filter, xs, us)
        t_ref = time_steps(reference.filter, xs[:baseline_steps], us[:baseline_steps])
        t_rebuilt = time_steps(rebuilt.filter, xs[: baseline_steps // 5], us[: baseline_steps // 5])
        worst = 0.0  # largest input difference where both found a solution
        for x, u in zip(xs[:200], us[:200], strict=True):
            mine, theirs = ours.filter(x, u), reference.filter(x, u)
            if mine.feasible and theirs is not None:
                worst = max(worst, float(np.abs(mine.u - theirs).max()))
        results = [ours.filter(x, u) for x, u in zip(xs[:2000], us[:2000], strict=True)]
        active = float(np.mean([r.active for r in results]))
        infeasible = float(np.mean([not r.feasible for r in results]))
        rows.append(
            {
                "centres": len(model.centers),
                "ours_median_us": float(np.median(t_ours)),
                "ours_p99_us": float(np.percentile(t_ours, 99)),
                "ours_p999_us": float(np.percentile(t_ours, 99.9)),
                "cvxpy_median_us": float(np.median(t_ref)),
                "cvxpy_p99_us": float(np.percentile(t_ref, 99)),
                "cvxpy_rebuilt_median_us": float(np.median(t_rebuilt)),
                "ratio_median": float(np.median(t_ref) / np.median(t_ours)),
                "ratio_rebuilt_median": float(np.median(t_rebuilt) / np.median(t_ours)),
                "ratio_p99": float(np.percentile(t_ref, 99) / np.percentile(t_ours, 99)),
                "active_share": active,
                "infeasible_share": infeasible,
                "max_abs_diff_vs_cvxpy": worst,
            }
        )
    return rows


def worlds(names: list[str], runs: int, episodes: int) -> list[dict]:
    rows = []
    for name in names:
        world = World.load(name)
        t0 = time.perf_counter()
        dataset = scripted_dataset(world, n_runs=runs, seed=0)
        t1 = time.perf_counter()
        result = fit(dataset, FitConfig(**world.fit))
        t2 = time.perf_counter()
        report = evaluate(result.model, world, episodes=episodes, seed=0)
        t3 = time.perf_counter()
        rows.append(
            {
                "world": name,
                "runs": len(dataset.demonstrations),
                "failures": len(dataset.failures),
                "fit": dict(world.fit),
                "centres": result.n_centers,
                "samples": result.n_samples,
                "fit_s": t2 - t1,
                "data_s": t1 - t0,
                "evaluate_s": t3 - t2,
                "report": report.to_json_dict(),
                "text": report.format(),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--centres", type=int, nargs="+", default=[100, 400, 1600])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--baseline-steps", type=int, default=1000)
    parser.add_argument("--worlds", nargs="*", default=["paper", "doorway", "cluttered"])
    parser.add_argument("--runs", type=int, default=48, help="scripted runs per world for the fit")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()

    lat = latency(args.centres, args.steps, args.baseline_steps)
    print(
        f"Filter step latency: {args.steps} steps ours; cvxpy + Clarabel on the first {args.baseline_steps} of the "
        f"same steps (parametrised, re-solved) and {args.baseline_steps // 5} (rebuilt every step)"
    )
    print(
        f"{'centres':>8} {'median':>9} {'p99':>9} {'p99.9':>9} {'cvxpy med':>10} {'cvxpy p99':>10} {'x median':>9} "
        f"{'x p99':>7} {'rebuilt med':>12} {'x':>6} {'active':>7} {'|du| max':>9}"
    )
    for r in lat:
        print(
            f"{r['centres']:>8} {r['ours_median_us']:>7.1f}us {r['ours_p99_us']:>7.1f}us {r['ours_p999_us']:>7.1f}us "
            f"{r['cvxpy_median_us']:>8.0f}us {r['cvxpy_p99_us']:>8.0f}us {r['ratio_median']:>8.0f}x {r['ratio_p99']:>6.0f}x "
            f"{r['cvxpy_rebuilt_median_us']:>10.0f}us {r['ratio_rebuilt_median']:>5.0f}x "
            f"{r['active_share']:>6.0%} {r['max_abs_diff_vs_cvxpy']:>9.1e}"
        )
    at400 = [r for r in lat if r["centres"] == 400]
    if at400:
        r = at400[0]
        print(
            f"target at 400 centres: p99 {r['ours_p99_us']:.1f} us (<= 100: {'met' if r['ours_p99_us'] <= 100 else 'NOT met'}), "
            f"{r['ratio_median']:.0f}x faster than cvxpy at the median ({'met' if r['ratio_median'] >= 100 else 'NOT met'})"
        )
    evaluation = worlds(args.worlds, args.runs, args.episodes) if args.worlds else []
    for row in evaluation:
        print()
        print(
            f"{row['world']}: {row['runs']} scripted runs ({row['failures']} failures), fit {row['fit']} -> "
            f"{row['centres']} centres in {row['fit_s']:.1f} s; evaluation {row['evaluate_s']:.1f} s"
        )
        print(row["text"])
        if row["world"] in ("paper", "doorway"):
            rep = row["report"]
            ok = (
                rep["unfiltered"]["collision_rate"] >= 0.5
                and rep["filtered"]["collision_rate"] == 0.0
                and rep["filtered"]["goal_rate"] >= 0.9
            )
            print(f"target (>= 50 % collisions without, none with, >= 90 % goal with): {'met' if ok else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"latency": lat, "worlds": [{k: v for k, v in r.items() if k != "text"} for r in evaluation]}, fh, indent=1)


if __name__ == "__main__":
    main()
