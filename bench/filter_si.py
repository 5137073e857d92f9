"""The paper's system: the single integrator's filter step beside a cvxpy QP, and its repeat driver.

    python bench/filter_si.py [--seeds 0 1 2] [--steps 5000] [--baseline-steps 1000]
                              [--periods 0.1 0.2] [--reckless 10] [--json OUT.json]

Two scenes, each fitted with ``casl.fit(dataset)`` (the defaults): the paper scenario
(:func:`casl.paper_dataset`, one obstacle) and two of it side by side
(:func:`casl.simulation.scenarios.two_obstacle_dataset`, two obstacles).

Latency, on each scene's model: ``SafetyFilter(model).filter(x, u)`` for positions near the runs
(their samples moved up to 5 cm) and uniform over the floor, commands uniform over the input
box. Four filters are timed on the same states: the step compiled (``_step.PointStep``), the
same with the sampled-data check at 0.1 s (``FilterConfig(dt=0.1)``, the one that stops the
repeats), the step in Python (``backend="python"``, the reference and fallback), and the
baseline: the same rows (:meth:`SafetyFilter.build`) solved by cvxpy + Clarabel, built once
with ``cp.Parameter`` and re-solved (``bench/filter_latency.py``'s ``CvxpyFilter``). Each is
timed against the baseline in turns of 25 steps (``time_pairs``: the machine's load weighs on
both alike), on the first ``--baseline-steps`` states; the p99 of each state's best of three
timings is printed beside the p99 (on a shared machine a single timing's tail holds its
interruptions).

Drivers (:mod:`casl.assessment.point_drivers`): three repeats of every failed run, flat out for
its contact, and a reckless driver flat out for each obstacle's goal from ``--reckless`` of its
starts (moved up to 3 cm), the input held for each ``--periods`` value, with the filter told
that period (``FilterConfig(dt=...)``) and without (the condition in continuous time only).

Targets (issue 29): p99 <= 100 us, >= 100x a cvxpy QP at p99, 0 repeat collisions.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from filter_latency import CvxpyFilter, time_pairs, time_steps

import casl
from casl.assessment.point_drivers import point_reckless, point_repeats
from casl.filter import FilterConfig, SafetyFilter
from casl.simulation.scenarios import (
    PaperScenario,
    paper_dataset,
    two_obstacle_dataset,
    two_obstacle_scenarios,
)

P99_TARGET_US = 100.0
RATIO_TARGET = 100.0


def scenes() -> dict:
    """Each scene's dataset maker and its scenarios (an obstacle, starts and a goal each)."""
    return {
        "paper (one obstacle)": (paper_dataset, [PaperScenario()]),
        "two obstacles": (two_obstacle_dataset, list(two_obstacle_scenarios())),
    }


def states(dataset: casl.Dataset, n: int, rng: np.random.Generator) -> np.ndarray:
    """Half near the runs (samples moved up to 5 cm), half uniform over their bounding box."""
    samples = np.concatenate([d.states for d in dataset.demonstrations])
    near = samples[rng.integers(len(samples), size=n - n // 2)]
    r, phi = 0.05 * np.sqrt(rng.uniform(size=len(near))), rng.uniform(0, 2 * np.pi, len(near))
    near = near + np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    lo, hi = samples.min(axis=0), samples.max(axis=0)
    xs = np.vstack([near, rng.uniform(lo, hi, (n // 2, 2))])
    return xs[rng.permutation(n)]


def figures(t: np.ndarray) -> dict:
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99))}


def latency(model, dataset, steps: int, baseline_steps: int) -> dict:
    rng = np.random.default_rng(0)
    xs = states(dataset, steps, rng)
    filters = {
        "compiled": SafetyFilter(model),
        "compiled, dt 0.1 s": SafetyFilter(model, config=FilterConfig(dt=0.1)),
        "python": SafetyFilter(model, backend="python"),
    }
    us = rng.uniform(filters["compiled"].u_min, filters["compiled"].u_max, (steps, 2))
    reference = CvxpyFilter(filters["compiled"], len(model.points))
    time_steps(reference.filter, xs[:20], us[:20])  # warm-up
    out: dict = {"compiled": filters["compiled"].compiled, "rows": len(model.points)}
    for name, f in filters.items():
        time_steps(f.filter, xs[:500], us[:500])  # warm-up
        alone = time_steps(f.filter, xs, us)
        best = np.min([time_steps(f.filter, xs, us) for _ in range(3)], axis=0)
        mine, theirs = time_pairs(
            f.filter, reference.filter, xs[:baseline_steps], us[:baseline_steps]
        )
        out[name] = {
            **figures(alone),
            "p99_best_of_3_us": float(np.percentile(best, 99)),
            "paired": figures(mine),
            "cvxpy": figures(theirs),
            "ratio_median": float(np.median(theirs) / np.median(mine)),
            "ratio_p99": float(np.percentile(theirs, 99) / np.percentile(mine, 99)),
        }
    worst = 0.0
    for x, u in zip(xs[:300], us[:300], strict=True):
        mine_u, theirs_u = filters["compiled"].filter(x, u), reference.filter(x, u)
        if mine_u.feasible and theirs_u is not None:
            worst = max(worst, float(np.abs(mine_u.u - theirs_u).max()))
    out["max_abs_diff_vs_cvxpy"] = worst
    return out


def drivers(model, dataset, scenarios, periods: list[float], seed: int, reckless: int) -> dict:
    """The repeat driver and the reckless one (``reckless`` starts per scenario, world starts
    moved up to 3 cm), each input held for each period, the filter told it and not."""
    obstacles = [(s.obstacle_center, s.obstacle_radius) for s in scenarios]
    rng = np.random.default_rng(seed)
    starts = [
        np.asarray(s.starts)[rng.integers(len(s.starts), size=reckless)]
        + rng.uniform(-0.03, 0.03, (reckless, 2))
        for s in scenarios
    ]
    out = {}
    for dt in periods:
        for told in (True, False):
            f = SafetyFilter(model, config=FilterConfig(dt=dt if told else None))
            r = point_repeats(f, dataset, obstacles, dt=dt, seed=seed)
            goals = [
                point_reckless(f, s0, s.goal, obstacles, dt=dt)
                for s, s0 in zip(scenarios, starts, strict=True)
            ]
            out[f"held {dt:g} s, {'told' if told else 'not told'}"] = {
                "episodes": r.episodes,
                "repeats": r.repeat_collisions,
                "collisions": r.collisions,
                "min_clearance": r.min_clearance,
                "closed_loop_median_us": r.latency_median_us,
                "closed_loop_p99_us": r.latency_p99_us,
                "reckless_episodes": sum(g.episodes for g in goals),
                "reckless_goals": sum(g.goals for g in goals),
                "reckless_collisions": sum(g.collisions for g in goals),
            }
    return out


def mark(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--baseline-steps", type=int, default=1000)
    parser.add_argument("--periods", type=float, nargs="+", default=[0.1, 0.2])
    parser.add_argument("--reckless", type=int, default=10, help="reckless starts per obstacle")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    rows = []
    for scene, (make, scenarios) in scenes().items():
        for seed in args.seeds:
            dataset = make(seed=seed)
            t0 = time.perf_counter()
            model = casl.fit(dataset).model
            fit_s = time.perf_counter() - t0
            lat = latency(model, dataset, args.steps, args.baseline_steps)
            rep = drivers(model, dataset, scenarios, args.periods, seed, args.reckless)
            rows.append({"scene": scene, "seed": seed, "latency": lat, "repeats": rep})
            print(
                f"\n{scene}, seed {seed}: {len(dataset.demonstrations)} runs "
                f"({len(dataset.failures)} failed), {len(model.centers)} centres, fit {fit_s:.2f} s; "
                f"step {'compiled' if lat['compiled'] else 'NOT COMPILED'}; "
                f"max |du| vs cvxpy {lat['max_abs_diff_vs_cvxpy']:.1e}"
            )
            print(
                f"  {'filter step':20} {'median':>8} {'p99':>8} {'p99 best/3':>11}   "
                f"{'paired: ours':>12} {'cvxpy':>8} {'p99 ours':>9} {'cvxpy':>8} "
                f"{'x median':>9} {'x p99':>7}   targets"
            )
            for name in ("compiled", "compiled, dt 0.1 s", "python"):
                f = lat[name]
                checks = {
                    "p99 <= 100 us": f["p99_us"] <= P99_TARGET_US,
                    ">= 100x cvxpy at p99": f["ratio_p99"] >= RATIO_TARGET,
                }
                print(
                    f"  {name:20} {f['median_us']:7.1f}u {f['p99_us']:7.1f}u "
                    f"{f['p99_best_of_3_us']:10.1f}u   {f['paired']['median_us']:11.1f}u "
                    f"{f['cvxpy']['median_us']:7.0f}u {f['paired']['p99_us']:8.1f}u "
                    f"{f['cvxpy']['p99_us']:7.0f}u {f['ratio_median']:8.0f}x "
                    f"{f['ratio_p99']:6.0f}x   "
                    + ", ".join(f"{k} {mark(v)}" for k, v in checks.items())
                )
            for name, r in rep.items():
                told = "not told" not in name
                target = f"; 0 repeats {mark(r['repeats'] == 0)}" if told else ""
                print(
                    f"  {name:20} repeat driver {r['repeats']:3d} repeats, {r['collisions']:3d} "
                    f"collisions in {r['episodes']}, closest {r['min_clearance']:+.3f}, closed "
                    f"loop {r['closed_loop_median_us']:.1f}/{r['closed_loop_p99_us']:.1f} us "
                    f"median/p99; reckless {r['reckless_goals']}/{r['reckless_episodes']} goal, "
                    f"{r['reckless_collisions']} collisions{target}"
                )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
