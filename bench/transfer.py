"""A person's margins carried to a room never driven, and to routes never driven (issue 25).

    python bench/transfer.py [--margins 0.15 0.3 0.5] [--worlds paper doorway cluttered]
                             [--runs 12] [--seeds 1] [--time-limit 90] [--part A B C]
                             [--below-level hold|climb] [--level 0.4]
                             [--creep-speed 0.3|none]

**Persons.** A simulated person has a known margin (0.15, 0.3 or 0.5 m of footprint
clearance): :func:`casl.simulation.drivers.person_dataset` drives their runs (two of every four keep
a little more room than the margin, one slips closer, one crashes) and rates them by the margin
(:func:`casl.simulation.drivers.rated_by_margin`: closer than it felt too close, the rest
comfortable).

**Part A, a world never driven.** Each bundled world is held out in turn: the person's runs in the
other two are fitted as one profile (``space="margins"``, :mod:`casl.learner.margins`) and the
person drives the held-out world with ``casl.SafetyFilter(model, world=world)``: the person-like
driver of ``bench/person.py`` (the app's keys, 0.25 s reaction, stray taps, the shortest route
keeping their margin, the held-recovery script), from every start of the world, ``--seeds``
seeds each. Beside it the same episodes with no assist, which is what the app gave before: fits
were per world, so a profile had no model on a floor it never drove (a positional ``h`` of other
floors' coordinates says nothing about this one). Reported: goal, held (no 0.3 m of progress in
20 s), collisions, repeats (none can be: nothing failed here), and the median closest approach
of the assisted chair against the person's margin, and against the most of it that a way from
the start to the goal can keep (:func:`room_allows`, "keepable": doorway's door leaves 0.15 m,
cluttered's corridors 0.335 m, paper's starts lie 0.45 m from a wall), since a person whose margin
is wider than the room cannot both keep it and reach the goal.

**Part B, routes never driven.** The person drives each world they drove, on the shortest route
(their runs were bent by a random cost field) from every start and every failed run's start, with
the margins ``h`` of all their runs, and with the positional ``h`` of that world's runs,
pessimistic (the wheelchair's default) and optimistic, on the same runs.

**Part C, a place that felt unsafe with nothing near.** The person's runs in paper keep away
from a spot (:data:`SPOT`) as from an obstacle, and a run that crossed it failed there; paper's
floor has nothing there. Fitted with the margins alone and with the positional residual
(``FitConfig.margin_residual``), the person drives paper's shortest routes, which cross it:
goal, held, collisions, and the share of episodes whose footprint went over the spot.

``--below-level`` and ``--level`` set the margins assist's :class:`casl.FilterConfig` (its
defaults otherwise): with ``--level 0.05`` (below the too-close runs' reward, so the door they
passed is above it) doorway still held 7 of 8 episodes of the 0.3 m person and one collided.

The issue's targets are printed beside the figures, "NOT MET" where they are not.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence

import numpy as np
from person import Episode, PersonStyle, drive, failed_starts, mark_repeats

import casl
from casl.assessment.evaluation import failures_of
from casl.simulation.drivers import person_dataset

WORLDS = ["paper", "doorway", "cluttered"]


def margins_config(dataset: casl.Dataset) -> casl.FitConfig:
    return casl.fit_config_for(dataset, overrides={"space": "margins"}).config


def floor_config(dataset: casl.Dataset, unexplored: str) -> casl.FitConfig:
    return casl.fit_config_for(
        dataset, overrides={"space": "floor", "unexplored": unexplored}
    ).config


def episodes(
    world: casl.World,
    starts: Sequence[int | casl.Pose],
    assist: casl.SafetyFilter | None,
    *,
    seeds: int,
    time_limit: float,
    style: PersonStyle,
) -> list[Episode]:
    out = []
    for i, start in enumerate(starts):
        for s in range(seeds):
            out.append(
                drive(world, start, assist, seed=1000 * s + i, time_limit=time_limit, style=style)
            )
    return out


ROOM_GRID = 0.02  # [m] the grid room_allows() reads the floor's clearance on


def room_allows(world: casl.World, start: casl.Pose, radius: float) -> float:
    """The most footprint clearance [m] any way from ``start`` to the goal can keep: the largest
    ``t`` with start and goal connected in ``{clearance >= t}`` (a bottleneck path, on a 2 cm
    grid), the start's own clearance included. A person whose margin is wider than this cannot
    reach the goal and keep their margin."""
    from scipy import ndimage

    xmin, xmax, ymin, ymax = world.bounds
    xs = np.arange(xmin, xmax + 1e-9, ROOM_GRID)
    ys = np.arange(ymin, ymax + 1e-9, ROOM_GRID)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
    clearance = world.obstacle_distance(grid.reshape(-1, 2), radius).reshape(grid.shape[:2])

    def cell(x: float, y: float) -> tuple[int, int]:
        return round((x - xmin) / ROOM_GRID), round((y - ymin) / ROOM_GRID)

    a, b = cell(start.x, start.y), cell(*world.goal.center)
    lo, hi = 0.0, float(min(clearance[a], clearance[b]))
    for _ in range(20):  # bisect the bottleneck to 2 mm at most
        mid = 0.5 * (lo + hi)
        labels, _ = ndimage.label(clearance >= mid, structure=np.ones((3, 3)))
        if labels[a] != 0 and labels[a] == labels[b]:
            lo = mid
        else:
            hi = mid
    return lo


def summary(label: str, eps: Sequence[Episode], margin: float | None = None) -> dict:
    n = max(len(eps), 1)
    row = {
        "label": label,
        "n": len(eps),
        "goal": sum(e.outcome == "goal" for e in eps) / n,
        "held": sum(e.held for e in eps) / n,
        "collisions": sum(e.outcome == "collision" for e in eps) / n,
        "repeats": sum(e.repeat for e in eps),
        "closest": statistics.median([e.min_clearance for e in eps]) if eps else float("nan"),
    }
    if margin is not None:
        row["margin"] = margin
    return row


def show(row: dict) -> str:
    margin = f" margin {row['margin']:.2f} m" if "margin" in row else ""
    if "keepable" in row:  # the most of the margin a way to the goal keeps (room_allows)
        margin += f" (keepable {row['keepable']:.2f} m)"
    return (
        f"  {row['label']:34} n={row['n']:3d} goal {100 * row['goal']:5.1f} %  held "
        f"{100 * row['held']:5.1f} %  collisions {100 * row['collisions']:5.1f} %  repeats "
        f"{row['repeats']:2d}  closest (median) {row['closest']:.2f} m{margin}"
    )


def filter_config(args: argparse.Namespace) -> casl.FilterConfig:
    """The margins assist's settings: the defaults, with ``--below-level``, ``--level`` and
    ``--creep-speed`` if given."""
    chosen = {"below_level": args.below_level, "level": args.level}
    settings = {k: v for k, v in chosen.items() if v is not None}
    if args.creep_speed is not None:
        creep = args.creep_speed.lower()
        settings["creep_speed"] = None if creep == "none" else float(creep)
    return casl.FilterConfig(**settings)


def part_a(args: argparse.Namespace) -> list[dict]:
    rows = []
    for margin in args.margins:
        data = {
            w: person_dataset(casl.World.load(w), margin, n_runs=args.runs) for w in args.worlds
        }
        for held_out in args.worlds:
            world = casl.World.load(held_out)
            train = [data[w] for w in args.worlds if w != held_out]
            t0 = time.perf_counter()
            result = casl.fit(train, margins_config(train[0]))
            model = result.model
            assist = casl.SafetyFilter(model, world=world, config=filter_config(args))
            fit_s = time.perf_counter() - t0
            style = PersonStyle(margin=margin)
            starts = list(range(len(world.starts)))
            on = episodes(
                world, starts, assist, seeds=args.seeds, time_limit=args.time_limit, style=style
            )
            off = episodes(
                world, starts, None, seeds=args.seeds, time_limit=args.time_limit, style=style
            )
            level_at = model.clearance_at(assist.level)
            print(
                f"margin {margin:.2f} m, held out {held_out} (learned from "
                f"{' and '.join(model.worlds)}; h = level at {level_at or float('nan'):.2f} m of "
                f"clearance; fit and floor {fit_s:.2f} s):",
                flush=True,
            )
            radius = casl.WheelchairConfig().radius
            rooms = {i: room_allows(world, world.starts[i], radius) for i in starts}
            keepable = [min(margin, rooms[i]) for i in starts for _ in range(args.seeds)]
            for label, eps in (("margins h, assist", on), ("no model here (the app before)", off)):
                row = summary(label, eps, margin)
                # the closest approach against the most of the margin a way to the goal keeps
                row["keepable"] = statistics.median(keepable)
                row["off_keepable"] = statistics.median(
                    [e.min_clearance - k for e, k in zip(eps, keepable, strict=True)]
                )
                row.update(world=held_out, part="A")
                rows.append(row)
                print(show(row), flush=True)
    return rows


def part_b(args: argparse.Namespace) -> list[dict]:
    rows = []
    for margin in args.margins:
        data = {
            w: person_dataset(casl.World.load(w), margin, n_runs=args.runs) for w in args.worlds
        }
        everything = casl.fit(list(data.values()), margins_config(data[args.worlds[0]])).model
        for name in args.worlds:
            world = casl.World.load(name)
            ds = data[name]
            starts: list[int | casl.Pose] = [*range(len(world.starts)), *failed_starts(ds)]
            style = PersonStyle(margin=margin)
            print(f"margin {margin:.2f} m, {name}, routes never driven:", flush=True)
            assists = {
                "margins h (all worlds' runs)": casl.SafetyFilter(
                    everything, world=world, config=filter_config(args)
                ),
                "positional h, pessimistic": casl.SafetyFilter(
                    casl.fit(ds, floor_config(ds, "pessimistic")).model
                ),
                "positional h, optimistic": casl.SafetyFilter(
                    casl.fit(ds, floor_config(ds, "optimistic")).model
                ),
            }
            shown = np.array(
                [f.contact for f in failures_of(assists["positional h, pessimistic"].model)]
            )
            for label, assist in assists.items():
                eps = episodes(
                    world, starts, assist, seeds=args.seeds, time_limit=args.time_limit, style=style
                )
                mark_repeats(eps, shown.reshape(-1, 2))
                row = summary(label, eps, margin)
                row.update(world=name, part="B")
                rows.append(row)
                print(show(row), flush=True)
    return rows


SPOT = (6.2, 5.45)  # [m] in paper, on every start's shortest route to the goal
SPOT_RADIUS = 0.25  # [m]


def with_spot(world: casl.World) -> casl.World:
    """``world`` as the person of part C feels it: a spot at :data:`SPOT` they keep away from
    as from an obstacle (a wet patch, a step), which the floor's geometry does not have."""
    spot = {"kind": "circle", "center": list(SPOT), "radius": SPOT_RADIUS}
    doc = world.model_dump(mode="json")
    return casl.World.model_validate({**doc, "obstacles": [*doc["obstacles"], spot]})


def entered_spot(e: Episode, radius: float) -> bool:
    """Whether the chair's footprint went over the spot."""
    return bool(np.hypot(*(e.path[:, :2] - SPOT).T).min() < SPOT_RADIUS + radius)


def part_c(args: argparse.Namespace) -> list[dict]:
    """A place that felt unsafe with nothing near (``FitConfig.margin_residual``): the person's
    runs in paper keep away from a spot as from an obstacle, and the runs that crossed it failed
    there; the real floor has nothing there. The margins alone cannot see the spot; a positional
    residual on paper's floor can. The person then drives paper's shortest routes, which cross
    it."""
    rows = []
    world = casl.World.load("paper")
    radius = casl.WheelchairConfig().radius
    for margin in args.margins:
        runs = person_dataset(with_spot(world), margin, n_runs=args.runs)
        at_spot = [
            d
            for d in runs.failures
            if np.hypot(*(np.asarray(d.metadata.get("contact", (0, 0))) - SPOT)).min()
            <= SPOT_RADIUS + 0.05
        ]
        config = margins_config(runs)
        fits = {
            "margins h alone": casl.fit(runs, config).model,
            "margins h + residual": casl.fit(
                runs, config.model_copy(update={"margin_residual": True})
            ).model,
        }
        print(
            f"margin {margin:.2f} m, paper with a spot at {SPOT} ({len(at_spot)} of "
            f"{len(runs.failures)} failed runs failed there):",
            flush=True,
        )
        style = PersonStyle(margin=margin)
        starts = list(range(len(world.starts)))
        conditions: dict[str, casl.SafetyFilter | None] = {
            label: casl.SafetyFilter(model, world=world, config=filter_config(args))
            for label, model in fits.items()
        }
        conditions["no assist"] = None
        for label, assist in conditions.items():
            eps = episodes(
                world, starts, assist, seeds=args.seeds, time_limit=args.time_limit, style=style
            )
            row = summary(label, eps, margin)
            row.update(
                world="paper", part="C", spot=sum(entered_spot(e, radius) for e in eps) / len(eps)
            )
            rows.append(row)
            print(f"{show(row)}  over the spot {100 * row['spot']:5.1f} %", flush=True)
    return rows


def targets(rows: list[dict]) -> None:
    def pooled(part: str, label: str, key: str) -> float:
        sel = [r for r in rows if r["part"] == part and r["label"].startswith(label)]
        n = sum(r["n"] for r in sel)
        return (
            sum(r[key] * r["n"] for r in sel) / max(n, 1)
            if key != "repeats"
            else sum(r[key] for r in sel)
        )

    checks = []
    if any(r["part"] == "B" for r in rows):
        checks += [
            ("B: held <= 2 %", pooled("B", "margins", "held"), lambda v: v <= 0.02, True),
            (
                "B: collisions <= 2 %",
                pooled("B", "margins", "collisions"),
                lambda v: v <= 0.02,
                True,
            ),
            ("B: repeat crashes 0", pooled("B", "margins", "repeats"), lambda v: v == 0, False),
            ("B: goal >= 90 %", pooled("B", "margins", "goal"), lambda v: v >= 0.9, True),
        ]
    if any(r["part"] == "A" for r in rows):
        checks += [
            (
                "A: collisions <= 5 %",
                pooled("A", "margins", "collisions"),
                lambda v: v <= 0.05,
                True,
            ),
            ("A: goal >= 85 %", pooled("A", "margins", "goal"), lambda v: v >= 0.85, True),
        ]
        for m in sorted({r["margin"] for r in rows if r["part"] == "A"}):
            sel = [
                r["closest"]
                for r in rows
                if r["part"] == "A" and r["label"].startswith("margins") and r["margin"] == m
            ]
            med = statistics.median(sel)
            checks.append(
                (
                    f"A: closest approach within 0.1 m of {m:.2f}",
                    med,
                    lambda v, m=m: abs(v - m) <= 0.1,
                    False,
                )
            )
            off = statistics.median(
                [
                    r["off_keepable"]
                    for r in rows
                    if r["part"] == "A" and r["label"].startswith("margins") and r["margin"] == m
                ]
            )
            checks.append(
                (
                    f"A: ... of min({m:.2f}, what the room allows)",
                    off,
                    lambda v: abs(v) <= 0.1,
                    False,
                )
            )
    print("\ntargets (with the margins assist):")
    for what, value, ok, share in checks:
        shown = f"{100 * value:.1f} %" if share else f"{value:.2f}"
        print(f"  {what:44} {shown:>8}  {'met' if ok(value) else 'NOT MET'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margins", nargs="*", type=float, default=[0.15, 0.3, 0.5])
    parser.add_argument("--worlds", nargs="*", default=WORLDS)
    parser.add_argument("--runs", type=int, default=12, help="runs per person and world")
    parser.add_argument("--seeds", type=int, default=1, help="episodes per start")
    parser.add_argument("--time-limit", type=float, default=90.0)
    parser.add_argument("--part", nargs="*", default=["A", "B", "C"], choices=["A", "B", "C"])
    parser.add_argument(
        "--below-level",
        choices=["hold", "climb"],
        default=None,
        help="the margins assist's FilterConfig.below_level (default: FilterConfig's)",
    )
    parser.add_argument(
        "--level", type=float, default=None, help="the margins assist's FilterConfig.level"
    )
    parser.add_argument(
        "--creep-speed",
        default=None,
        help="the margins assist's FilterConfig.creep_speed [m/s] ('none': hold below the level)",
    )
    args = parser.parse_args()
    rows = []
    if "A" in args.part:
        print("Part A: a world never driven\n")
        rows += part_a(args)
    if "B" in args.part:
        print("\nPart B: routes never driven\n")
        rows += part_b(args)
    if "C" in args.part:
        print("\nPart C: a place that felt unsafe with nothing near\n")
        rows += part_c(args)
    targets(rows)


if __name__ == "__main__":
    main()
