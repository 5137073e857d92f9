"""Where a refit's time goes, part by part, on the app's own path (one process, no browser).

For each world, the runs *Load example runs* gives (12 scripted runs) and, with ``--runs``, a
larger profile: the parts of one refit as the app runs them, each timed on its own.

* **solver process** (:func:`app.fitting.compute`): ``build`` and ``solve`` of the program
  (:class:`casl.FitResult`'s timings; a fit that needs narrow centres solves twice), ``draw``
  (:func:`app.fitting.draw_model`: the heat map, contours, credit markers), ``uncertainty``
  (:func:`app.fitting.draw_uncertainty`), ``suggest`` (:func:`app.fitting.suggestions_for`);
* **transport**: pickling the job to the solver process and the product back, and unpickling;
* **server** (:meth:`app.profiles.ProfileHub.request_fit`'s ``done`` and the tab's
  ``_show_model``): ``store`` (saving the model), ``flips`` (:func:`app.fitting.sign_flips`),
  ``filter`` (building the assist's :class:`casl.SafetyFilter`), ``png`` (encoding the heat map
  and uncertainty images as the scene sends them).

Each figure has its **baseline** beside it, measured in the same process: the code before
issue 29's changes to these parts, reconstructed from the references kept beside them
(:func:`casl.drawing.render.explored_mask_rows` for the unexplored hatching,
:func:`casl.drawing.render.rbf_grid_direct` for ``h`` on the floor's grids, no
``FloorDrawing.safe`` grid, OpenBLAS's default threads in the solver process rather than one
(:func:`app.pools.blas_threads`), no kept solver (``FitConfig.solver_reuse=0``), and the refit's
sign flips from both models (as :func:`app.fitting.sign_flips` does) instead of the drawings'
grids (:func:`app.fitting.flips_between`).

**Load example runs, click to map**: the app's own path without the browser: the 12 runs read
(:func:`casl.simulation.examples.example_dataset`, shipped pre-simulated; the baseline simulates
them, the first time in the process as after a server start), stored, and fitted and
drawn by the app's :class:`app.fitting.FitService` in its solver process, until the world's
product is there (plus the PNG encoding the tab does). Target <= 2 s on every world.

Two refits per world and size: **after a new run** (a program of a new sparsity pattern: a new
solver) and **after a re-rating** (one run's reward changed: the solver kept from the fit before
solves it, ``FitConfig.solver_reuse``; the baseline sets up a new one).

``--solve-profile`` prints the solve's size (rows, variables, nonzeros), Clarabel's iterations,
the share of its setup (ordering, symbolic factorisation) against the iterations, and the solve of
the rows that bind at the optimum only: the most any working set (constraint generation) could
save, as a bound, with the working set known in advance.

Targets (issue 29): a refit to the floor in <= 0.5 s at the median on paper and doorway and
<= 1 s on cluttered, with 8 tabs driving (this bench runs none: see ``bench/app_load.py``).

    python bench/refit.py [--worlds paper doorway cluttered] [--runs 12 20] [--repeat 3]
        [--solve-profile] [--no-examples]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import app.fitting
from app.fitting import (
    FLIP_RESOLUTION,
    FitProduct,
    FitService,
    barrier_points,
    draw_model,
    draw_uncertainty,
    flips_between,
    suggestions_for,
)
from app.pools import blas_threads
from app.profiles import ProfileHub
from casl import fit_config_for
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.data.world import World
from casl.drawing import render
from casl.filter import SafetyFilter
from casl.learner import FitConfig, fit
from casl.learner.solver import forget_solvers
from casl.simulation import drivers, examples
from casl.simulation.drivers import scripted_dataset
from casl.simulation.examples import EXAMPLE_RUNS
from casl.simulation.sim import WheelchairConfig
from casl.storage import Store

TARGETS = {"paper": 0.5, "doorway": 0.5, "cluttered": 1.0}


def png_bytes(image: np.ndarray) -> int:
    """Encode ``image`` as PNG with viser's own encoder (what ``add_image(format="png")`` runs)."""
    from viser._scene_api import _encode_image_binary

    return len(_encode_image_binary(image, "png")[1])


def example_dataset(world: World, n_runs: int) -> Dataset:
    data = scripted_dataset(world, n_runs=n_runs, seed=0, config=WheelchairConfig())
    return Dataset.model_validate(
        {
            **data.model_dump(exclude={"demonstrations"}),
            "world": world.name,
            "demonstrations": [
                d.model_copy(update={"world": world.name, "id": f"r{i}"})
                for i, d in enumerate(data.demonstrations)
            ],
        }
    )


@contextlib.contextmanager
def baseline_code(on: bool):
    """With ``on``: the drawing as it was before issue 29's changes (module docstring)."""
    if not on:
        yield
        return
    saved = render.explored_mask, render.rbf_grid, app.fitting.safe_grid
    render.explored_mask = render.explored_mask_rows
    render.rbf_grid = render.rbf_grid_direct
    app.fitting.safe_grid = lambda *args, **kwargs: None
    try:
        yield
    finally:
        render.explored_mask, render.rbf_grid, app.fitting.safe_grid = saved


@contextlib.contextmanager
def solver_process(baseline: bool):
    """The BLAS threads of the fit's solver process (one, ``app.pools.fit_process``; the
    baseline's: the default), then back to the server's."""
    if baseline:
        yield
        return
    before = blas_threads(1)
    try:
        yield
    finally:
        if before is not None:
            blas_threads(before)


def baseline_sign_flips(old: SafetyModel, new: SafetyModel, bounds: tuple[float, ...]) -> None:
    """:func:`app.fitting.sign_flips` as the server ran it before: both models on the grid."""
    xs, ys = render.floor_grid(bounds, FLIP_RESOLUTION)
    before = render.rbf_grid(old.centers, old.theta, old.kernel_widths, old.bias, xs, ys) >= 0
    after = render.rbf_grid(new.centers, new.theta, new.kernel_widths, new.bias, xs, ys) >= 0
    render.contour_segments((before != after).astype(float), xs, ys, 0.5)


def one_refit(
    world: World,
    dataset: Dataset,
    store_dir: Path,
    *,
    baseline: bool = False,
    before: Dataset | None = None,
) -> dict[str, float]:
    """The parts of one refit [s] (module docstring); ``baseline``: with the code before;
    ``before``: the runs as they were before a re-rating, fitted first (untimed), so that the
    solver of their program is kept as in the app's solver process (the baseline keeps none)."""
    config = fit_config_for(dataset, world, None, service=not baseline).config
    forget_solvers()  # a refit after a new run: no kept solver of its pattern
    if before is not None:
        fit(before, config)
    with baseline_code(baseline):
        return _one_refit(world, dataset, store_dir, baseline, config)


def rerated(dataset: Dataset) -> Dataset:
    """``dataset`` after one re-rating: its first safe run's reward 20 % lower."""
    demos = list(dataset.demonstrations)
    i = next(k for k, d in enumerate(demos) if d.label == "safe")
    demos[i] = demos[i].model_copy(update={"reward": 0.8 * demos[i].reward})
    return dataset.with_demonstrations(demos)


def _one_refit(
    world: World, dataset: Dataset, store_dir: Path, baseline: bool, config: FitConfig
) -> dict[str, float]:
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    job = pickle.dumps((dataset, config, world.bounds))
    pickle.loads(job)
    t["transport"] = time.perf_counter() - t0
    with solver_process(baseline):  # the parts the solver process runs
        result = fit(dataset, config)
        t["build"], t["solve"] = result.build_time, result.solve_time
        t["reused"] = float(result.solution.reused)
        t0 = time.perf_counter()
        drawing = draw_model(
            result.model,
            world.bounds,
            [d.label for d in dataset.demonstrations],
            [d.reward for d in dataset.demonstrations],
            result.credit,
            samples=barrier_points(result.model, [d.states for d in dataset.demonstrations]),
            failures=barrier_points(result.model, [d.states for d in dataset.failures]),
        )
        t["draw"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        uncertainty = draw_uncertainty(result, dataset, world.bounds)
        t["uncertainty"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        suggestions_for(dataset, result)
        t["suggest"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    back = pickle.dumps((result, drawing, uncertainty))
    pickle.loads(back)
    t["transport"] += time.perf_counter() - t0
    t["kB back"] = len(back) / 1e3
    with Store(store_dir / "refit.db") as store:
        name = f"p{time.perf_counter_ns()}"
        store.create_profile(name)
        profile = store.open_profile(name)
        t0 = time.perf_counter()
        profile.save_model(result, world=world.name)
        t["store"] = time.perf_counter() - t0
    product = FitProduct(result, result.model, drawing, 0.0, 0.0)
    t0 = time.perf_counter()
    if baseline:
        baseline_sign_flips(result.model, result.model, world.bounds)
    else:
        flips_between(product, product, world.bounds)
    t["flips"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    SafetyFilter(result.model, WheelchairConfig().dynamics())
    t["filter"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    png_bytes(drawing.image)
    png_bytes(uncertainty)
    t["png"] = time.perf_counter() - t0
    return t


PARTS = ("build", "solve", "draw", "uncertainty", "suggest", "transport", "store", "flips")
PARTS += ("filter", "png")


def load_examples(world: World, store_dir: Path, *, baseline: bool = False) -> float:
    """[s] from *Load example runs*'s click to the world's product (module docstring);
    ``baseline``: the runs simulated as the click did before (the first time in the process)."""
    drivers._remembered_run.cache_clear()  # as the first click after a server start
    service = FitService()
    try:
        service._executor().submit(app.fitting._warm_up).result(timeout=120)  # at server start
        with Store(store_dir / f"examples-{world.name}-{baseline}.db") as store:
            store.create_profile("bench")
            hub = ProfileHub(store.open_profile("bench"), service)
            t0 = time.perf_counter()
            if baseline:
                dataset = scripted_dataset(
                    world, n_runs=EXAMPLE_RUNS, seed=0, config=WheelchairConfig()
                )
            else:  # what the button does (app.panels.files): the shipped runs
                dataset = examples.example_dataset(world, WheelchairConfig())
            hub.load_examples(world, dataset)
            if not service.wait_idle(120):
                raise RuntimeError("the example runs' fit did not finish in 120 s")
            product = hub.view(world.name).product
            if product is None:
                raise RuntimeError(
                    f"no model after loading example runs: {hub.view(world.name).error}"
                )
            png_bytes(product.drawing.image)
            if product.drawing.uncertainty is not None:
                png_bytes(product.drawing.uncertainty)
            return time.perf_counter() - t0
    finally:
        service.close()


def solve_profile(world: World, dataset: Dataset) -> str:
    """The solve's size, iterations, setup share, and the bound on a working set (docstring)."""
    import clarabel
    import scipy.sparse as sp

    from casl.learner.program import build_program
    from casl.learner.solver import clarabel_settings

    program = build_program(dataset, fit_config_for(dataset, world, None).config)
    P, q, A, b = program.P, program.q, program.A, program.b

    def run(P, q, A, b, **settings) -> tuple[float, float, object]:
        s = clarabel_settings()
        for k, v in settings.items():
            setattr(s, k, v)
        t0 = time.process_time()
        solver = clarabel.DefaultSolver(P, q, A, b, [clarabel.NonnegativeConeT(A.shape[0])], s)
        t1 = time.process_time()
        result = solver.solve()
        return t1 - t0, time.process_time() - t1, result

    setup, iterate, full = run(P, q, A, b)
    z = np.asarray(full.x)
    # the rows that bind: a hard row at its bound, a soft row at its bound or paying slack
    n_xi, n_var = program.n_xi, A.shape[1]
    rows = A.shape[0] - n_xi
    binds = (b - A @ z)[:rows] < 1e-4
    soft = np.arange(rows - n_xi, rows)
    keep_var = np.ones(n_var, dtype=bool)
    keep_var[n_var - n_xi :] = binds[soft] | (z[n_var - n_xi :] > 1e-6)
    binds[soft] = keep_var[n_var - n_xi :]
    keep = np.concatenate([binds, keep_var[n_var - n_xi :]])
    Pk = sp.csc_matrix(P[keep_var][:, keep_var])
    Ak = sp.csc_matrix(A.tocsr()[keep][:, keep_var])
    s2, i2, bound = run(Pk, q[keep_var], Ak, b[keep])
    return (
        f"{rows} rows ({len(program.lower)} lower bounds, {len(program.failure_rows)} failure, "
        f"{len(program.contact_points)} contact, {len(program.frontier_points)} frontier) + "
        f"{n_xi} slack signs; {n_var} variables ({program.n_theta} centres); nnz A {A.nnz}, "
        f"P {P.nnz}; {full.iterations} iterations; CPU setup {setup:.3f} s + iterations "
        f"{iterate:.3f} s. Only the {int(binds.sum())} binding rows: {bound.iterations} "
        f"iterations, {s2 + i2:.3f} s ({(s2 + i2) / (setup + iterate):.0%} of the full solve)"
    )


def report(
    name: str,
    n: int,
    kind: str,
    world: World,
    dataset: Dataset,
    before: Dataset | None,
    store_dir: Path,
    repeat: int,
) -> None:
    """One line: the median refit's parts now and in the baseline, beside the target."""
    runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    for i in range(repeat):  # interleaved, each first in turn: the machine's load hits both alike
        for base in (True, False)[:: 1 if i % 2 else -1]:
            runs[base].append(one_refit(world, dataset, store_dir, baseline=base, before=before))
    med = {
        base: {p: statistics.median(r[p] for r in rs) for p in (*PARTS, "kB back", "reused")}
        for base, rs in runs.items()
    }
    total = {base: sum(m[p] for p in PARTS) for base, m in med.items()}
    target = TARGETS.get(name)
    ok = (
        ""
        if target is None
        else (
            f" (target <= {target:.1f} s with the drawing sent: "
            f"{'met' if total[False] <= target else 'NOT MET'})"
        )
    )
    parts = ", ".join(f"{p} {1e3 * med[False][p]:.0f}/{1e3 * med[True][p]:.0f}" for p in PARTS)
    kept = "kept solver" if med[False]["reused"] else "new solver"
    print(
        f"{name}, {n} runs, refit {kind} ({kept}): {total[False]:.2f} s, baseline "
        f"{total[True]:.2f} s{ok}; ms now/baseline: {parts}; {med[False]['kB back']:.0f} kB back"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worlds", nargs="+", default=["paper", "doorway", "cluttered"])
    parser.add_argument("--runs", type=int, nargs="+", default=[12, 20])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--solve-profile", action="store_true")
    parser.add_argument("--no-examples", action="store_true", help="skip Load example runs")
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.worlds:
            world = World.load(name)
            if not args.no_examples:
                took = load_examples(world, Path(tmp))
                before = load_examples(world, Path(tmp), baseline=True)
                print(
                    f"{name}: Load example runs, click to map (no browser): {took:.2f} s, "
                    f"baseline {before:.2f} s (target <= 2.0 s: "
                    f"{'met' if took <= 2.0 else 'NOT MET'})"
                )
            for n in args.runs:
                dataset = example_dataset(world, n)
                if args.solve_profile:
                    print(f"{name}, {n} runs, solve: {solve_profile(world, dataset)}")
                for kind, data, before in (
                    ("after a new run", dataset, None),
                    ("after a re-rating", rerated(dataset), dataset),
                ):
                    report(name, n, kind, world, data, before, Path(tmp), args.repeat)
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
