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

*Load example runs* also simulates its 12 runs first (printed per world): the click-to-map
time is that, storing them, and the refit of 12 runs.

Targets (issue 29): a refit to the floor in <= 0.5 s at the median on paper and doorway and
<= 1 s on cluttered, with 8 tabs driving (this bench runs none: see ``bench/app_load.py``).

    python bench/refit.py [--worlds paper doorway cluttered] [--runs 20] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import pickle
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.fitting import barrier_points, draw_model, draw_uncertainty, sign_flips, suggestions_for
from casl import fit_config_for
from casl.data.demonstrations import Dataset
from casl.data.world import World
from casl.filter import SafetyFilter
from casl.learner import fit
from casl.simulation.drivers import scripted_dataset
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


def one_refit(world: World, dataset: Dataset, store_dir: Path) -> dict[str, float]:
    """The parts of one refit [s] (module docstring)."""
    t: dict[str, float] = {}
    config = fit_config_for(dataset, world, None).config
    t0 = time.perf_counter()
    job = pickle.dumps((dataset, config, world.bounds))
    pickle.loads(job)
    t["transport"] = time.perf_counter() - t0
    result = fit(dataset, config)
    t["build"], t["solve"] = result.build_time, result.solve_time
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
    t0 = time.perf_counter()
    sign_flips(result.model, result.model, world.bounds)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--worlds", nargs="+", default=["paper", "doorway", "cluttered"])
    parser.add_argument("--runs", type=int, nargs="+", default=[12, 20])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.worlds:
            world = World.load(name)
            t0 = time.perf_counter()
            scripted_dataset(world, n_runs=12, seed=0, config=WheelchairConfig())
            first = time.perf_counter() - t0
            t0 = time.perf_counter()
            scripted_dataset(world, n_runs=12, seed=0, config=WheelchairConfig())
            print(
                f"{name}: Load example runs simulates its 12 runs in {first:.2f} s the first "
                f"time in a process, {time.perf_counter() - t0:.3f} s after (casl.simulation.drivers remembers)"
            )
            for n in args.runs:
                dataset = example_dataset(world, n)
                runs = [one_refit(world, dataset, Path(tmp)) for _ in range(args.repeat)]
                med = {p: statistics.median(r[p] for r in runs) for p in (*PARTS, "kB back")}
                total = sum(med[p] for p in PARTS)
                target = TARGETS.get(name)
                ok = (
                    ""
                    if target is None
                    else (
                        f" (target <= {target:.1f} s with the drawing sent: "
                        f"{'met' if total <= target else 'NOT MET'})"
                    )
                )
                parts = ", ".join(f"{p} {1e3 * med[p]:.0f}" for p in PARTS)
                print(
                    f"{name}, {n} runs: {total:.2f} s{ok}; ms: {parts}; "
                    f"{med['kB back']:.0f} kB back"
                )
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
