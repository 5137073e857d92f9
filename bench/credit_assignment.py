"""Credit assignment and the learned safe set on several worlds, h evaluated from the model file.

    python bench/credit_assignment.py [--runs 24] [--seed 0]

Rows: the paper scenario (unit square, single integrator), the same with every run starting on
one side of the obstacle, and the wheelchair worlds (`paper`, `doorway`: walls with a gap,
`cluttered`: several obstacles; `hallway`, `office` and `lobby`, test worlds) driven by the scripted
drivers (unicycle, metres). Distances of the issue's targets (0.03 near an obstacle or a path, 0.1
far or near the data) are fractions of the unit square; in a world they are scaled by the floor's
larger side. Each world is fitted twice: with the defaults every entry point uses
(``casl.fit(dataset)``: ``h`` on the floor the footprint covers, so the ground truth is the
obstacles themselves), and with the former ``h`` on the one look-ahead point (which at a head-on
contact is ``radius - lookahead`` from the obstacle, so there the ground truth is each obstacle
grown by that much). Pessimistic unexplored space calls undriven floor unsafe, so "IoU" is low by
design on the worlds; "covered" and "contacts" are the figures that matter there.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import casl
from casl.assessment.metrics import evaluate_fit
from casl.data.world import World
from casl.simulation.drivers import scripted_dataset
from casl.simulation.sim import WheelchairConfig

COLUMNS = [
    ("contacts_blamed", "contacts", ">= 1.00"),
    ("success_samples_safe", "succ. safe", ">= 0.99"),
    ("near_obstacle_blamed", "near blamed", ">= 0.90"),
    ("on_safe_path_exonerated", "path exon.", ">= 0.90"),
    ("obstacle_covered", "covered", ">= 0.80"),
    ("iou", "IoU", ">= 0.50"),
    ("free_near_data_unsafe", "free unsafe", "<= 0.05/0.10"),
]


def _reload(result: casl.FitResult) -> casl.FitResult:
    """The same result with the model read back from its file, as an outside user would."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.json"
        result.model.save(path)
        model = casl.load_model(path)
    credit = result.credit
    h = model.h(credit.points) if credit.h.size else credit.h
    return type(result)(
        **{**result.__dict__, "model": model, "credit": type(credit)(**{**credit.__dict__, "h": h})}
    )


def _row(
    name: str, result: casl.FitResult, dataset: casl.Dataset, clearance, bounds, scale: float
) -> str:
    m = evaluate_fit(
        _reload(result),
        dataset,
        clearance,
        bounds=bounds,
        near_obstacle=0.03 * scale,
        on_path=0.03 * scale,
        far_from_obstacle=0.1 * scale,
        near_data=0.1 * scale,
    )
    cells = " ".join(
        f"{m.get(key, float('nan')):>{max(len(label), 5)}.2f}" for key, label, _ in COLUMNS
    )
    fit_s = result.build_time + result.solve_time
    return f"{name:<22} {result.n_samples:>7} {fit_s:>6.2f} {result.status:>8} {cells}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24, help="scripted runs per wheelchair world")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    header = f"{'world':<22} {'samples':>7} {'fit s':>6} {'status':>8} " + " ".join(
        f"{label:>{max(len(label), 5)}}" for _, label, _ in COLUMNS
    )
    print(header)
    print(
        f"{'target':<22} {'':>7} {'':>6} {'':>8} "
        + " ".join(f"{t:>{max(len(label), 5)}}" for _, label, t in COLUMNS)
    )
    print("-" * len(header))

    paper = casl.PaperScenario()
    one_sided = casl.PaperScenario(starts=((0.1, 0.1), (0.25, 0.05)))
    for name, sc in (("paper scenario", paper), ("paper, one side only", one_sided)):
        data = casl.paper_dataset(seed=args.seed, scenario=sc)
        print(_row(name, casl.fit(data), data, sc.clearance, sc.bounds, 1.0))

    chair = WheelchairConfig()
    tests_worlds = Path(__file__).resolve().parents[1] / "tests" / "data" / "worlds"
    untuned = tuple(str(tests_worlds / f"{w}.json") for w in ("hallway", "office", "lobby"))
    for world_name in ("paper", "doorway", "cluttered", *untuned):
        world = World.load(world_name)
        t0 = time.perf_counter()
        data = scripted_dataset(world, n_runs=args.runs, seed=args.seed)
        drive_s = time.perf_counter() - t0

        xmin, xmax, ymin, ymax = world.bounds
        scale = max(xmax - xmin, ymax - ymin)
        defaults = casl.fit_config_for(data).config
        for tag, config, grow in (
            ("footprint", defaults, 0.0),
            (
                "look-ahead",
                defaults.model_copy(update={"barrier": "lookahead"}),
                chair.radius - chair.lookahead,
            ),
        ):

            def clearance(points, world=world, grow=grow):
                return world.clearance(points, floor=False) - grow

            result = casl.fit(data, config)
            row = _row(f"{world.name} ({tag})", result, data, clearance, world.bounds, scale)
            print(f"{row}   (driving {drive_s:.1f} s)" if tag == "footprint" else row)


if __name__ == "__main__":
    main()
