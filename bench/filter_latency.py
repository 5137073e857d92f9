"""The assist per world: closed-loop figures of both drivers, and the filter step beside cvxpy.

    python bench/filter_latency.py [--worlds paper doorway cluttered tests/data/worlds/hallway.json
                                            tests/data/worlds/office.json
                                            tests/data/worlds/lobby.json]
                                   [--runs 12] [--seeds 0] [--episodes 50] [--steps 5000]
                                   [--baseline-steps 500] [--closed-loop-episodes 4] [--json OUT.json]

For each world and seed: :func:`casl.scripted_dataset` (12 runs by default, all four styles,
crashes included), fitted with ``casl.fit(dataset)`` (the defaults every entry point uses), and
:func:`casl.assessment.evaluation.evaluate` with ``casl.SafetyFilter(model)`` (the app's assist):
the reckless driver flat out for the goal and the repeat driver aimed at each crash, each without
and with the assist. In the same process, two baselines on the same runs and starts: the look-ahead
point alone (``barrier="lookahead"``, the ``casl.model/v1`` fit) with the evaluation's former assist
(alpha 2, level 0.5, turn weight 0.02), and with the app's former assist (alpha 1, level 0, unit
weights), the footprint fitted without the frontier and filtered at level 0.5 (the defaults
before the frontier), and the default fit filtered without the assist's top speed (``braking``
None, the default before it: flat out, this driver reached some goals only by overshooting,
too fast for the assist to brake; ``bench/keys.py``). ``tests/data/worlds/hallway.json`` was made as
a world nobody tuned on; the frontier was chosen because the assist failed there, so ``office.json``
and ``lobby.json``, made afterwards and never tuned on, are the untuned worlds now (``office``'s
goal lies behind a partition, where a driver that only heads for the goal cannot go; ``lobby``'s is
in reach round a desk).

Latency: on each world's fitted model, ``SafetyFilter(model).filter(x, u)`` for states near the
runs (their samples moved up to 0.3 m, any heading) and commands uniform over the whole input box
(harder than driving: random headings and the whole box give more binding rows and infeasible
steps, and each step lands in another part of the floor). Each step is timed once; on a shared
machine its p99 holds the machine's interruptions too, so the p99 of each state's best of three
timings is given beside it (the data's own tail). The step is the compiled one
(:mod:`casl.filter.compiled`) where the installation has it; the same filter with its step in
Python (the fallback and reference) is timed in turns with it on the same states, and the ratio
of the two printed. The baseline computes the same rows (one per barrier point in use, with the
filter's Python code) and solves the same QP with cvxpy + Clarabel, built once with
``cp.Parameter`` and re-solved each step: the ratio counts mostly the solve's cost.
The ratio is taken on the first ``--baseline-steps`` states, timed with both filters in turns of
25 steps (so that the machine's load, which changes over a run, weighs on both alike).
Closed loop: the filter steps of :func:`casl.assessment.evaluation.evaluate` (the assisted episodes
of both drivers, the box narrowed to the chair's acceleration limits each step, as in the app), from
the ``--episodes`` run or, with ``--episodes 0``, from ``--closed-loop-episodes`` episodes.

Targets (issue 8): repeat collisions 0 % on every world for both drivers; reckless collisions
<= 5 % (paper, doorway), <= 10 % (cluttered), goal >= 90 % (paper, doorway), >= 70 % (cluttered);
the same on the untuned world; contacts blamed 100 %; filter p99 <= 100 us and >= 100x cvxpy.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import cvxpy as cp
import numpy as np
from bench_worlds import DRIVEN_WORLDS

import casl
from casl.assessment.evaluation import EvaluationReport, evaluate
from casl.core.model import SafetyModel
from casl.filter import FilterConfig, SafetyFilter

TARGETS = {  # world: (max collisions, min goal) of the reckless driver with the assist
    "paper": (0.05, 0.90),
    "doorway": (0.05, 0.90),
    "cluttered": (0.10, 0.70),
    "hallway": (0.05, 0.90),
    "office": (0.05, 0.90),
    "lobby": (0.05, 0.90),
}
# The former assists had one class-K gain above and below the level (recovery = alpha), and no
# top speed of their own (braking None).
FORMER_EVALUATION = FilterConfig(alpha=2.0, recovery=2.0, level=0.5, turn_weight=0.02, braking=None)
FORMER_APP = dict(
    filter_config=FilterConfig(alpha=1.0, recovery=1.0, braking=None),
    alpha=1.0,
    level=0.0,
    weights=(1.0, 1.0),
)
BEFORE_FRONTIER = FilterConfig(level=0.5, recovery=2.0, braking=None)  # until the frontier was on
NO_TOP_SPEED = FilterConfig(braking=None)  # the default until the assist had a top speed


class CvxpyFilter:
    """The same rows through cvxpy + Clarabel: parametrised once (``rows`` rows, unused ones
    padded with ``0 . u >= -1``), re-solved every step."""

    def __init__(self, ours: SafetyFilter, rows: int):
        self.ours = ours
        self.c = cp.Parameter((rows, 2))
        self.d = cp.Parameter(rows)
        self.un = cp.Parameter(2)
        self.u = cp.Variable(2)
        w = np.sqrt(ours.weights)
        constraints = [self.c @ self.u >= self.d, self.u >= ours.u_min, self.u <= ours.u_max]
        self.problem = cp.Problem(
            cp.Minimize(cp.sum_squares(cp.multiply(w, self.u - self.un))), constraints
        )

    def filter(self, x: np.ndarray, u_nominal: np.ndarray) -> np.ndarray | None:
        problem = self.ours.build(x, u_nominal)
        k = len(problem.d)
        c = np.zeros(self.c.shape)
        d = np.full(self.d.shape, -1.0)
        c[:k], d[:k] = problem.c, problem.d
        self.c.value, self.d.value, self.un.value = c, d, u_nominal
        self.problem.solve(solver=cp.CLARABEL)
        return self.u.value


def time_steps(fn, xs, us) -> np.ndarray:
    out = np.empty(len(xs))
    clock = time.perf_counter
    for i in range(len(xs)):
        t0 = clock()
        fn(xs[i], us[i])
        out[i] = clock() - t0
    return out * 1e6


def time_pairs(fn_a, fn_b, xs, us, block: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """Both step functions on the same states, in turns of ``block`` steps each (which goes
    first alternates): a change of the machine's load during the run weighs on both alike, and
    within a turn each runs with its own data in the caches, as in its own control loop (one
    step of each in turn would leave each step the other's caches)."""
    a, b = np.empty(len(xs)), np.empty(len(xs))
    for k, start in enumerate(range(0, len(xs), block)):
        part = slice(start, start + block)
        turns = ((fn_a, a), (fn_b, b)) if k % 2 else ((fn_b, b), (fn_a, a))
        for fn, out in turns:
            out[part] = time_steps(fn, xs[part], us[part])
    return a, b


def latency(model: SafetyModel, dataset: casl.Dataset, steps: int, baseline_steps: int) -> dict:
    ours = SafetyFilter(model)
    rng = np.random.default_rng(0)
    samples = np.concatenate([d.states for d in dataset.demonstrations])
    pick = samples[rng.integers(len(samples), size=steps)]
    r, phi = 0.3 * np.sqrt(rng.uniform(size=steps)), rng.uniform(0, 2 * math.pi, steps)
    xs = np.column_stack(
        [
            pick[:, 0] + r * np.cos(phi),
            pick[:, 1] + r * np.sin(phi),
            rng.uniform(-math.pi, math.pi, steps),
        ]
    )
    us = rng.uniform(ours.u_min, ours.u_max, (steps, 2))
    reference = CvxpyFilter(ours, len(model.points))
    time_steps(ours.filter, xs[:500], us[:500])  # warm-up
    time_steps(reference.filter, xs[:20], us[:20])
    t_ours = time_steps(ours.filter, xs, us)
    t_mine, t_ref = time_pairs(
        ours.filter, reference.filter, xs[:baseline_steps], us[:baseline_steps]
    )
    best_of_3 = np.min([time_steps(ours.filter, xs, us) for _ in range(3)], axis=0)
    # The same filter with its step in Python (casl.filter.compiled's fallback and reference),
    # timed in turns with the compiled one on the same states.
    python = SafetyFilter(model, backend="python")
    time_steps(python.filter, xs[:500], us[:500])  # warm-up
    t_compiled, t_python = time_pairs(ours.filter, python.filter, xs, us)
    worst = 0.0
    for x, u in zip(xs[:200], us[:200], strict=True):
        mine, theirs = ours.filter(x, u), reference.filter(x, u)
        if mine.feasible and theirs is not None:
            worst = max(worst, float(np.abs(mine.u - theirs).max()))
    return {
        "centres": len(model.centers),
        "barrier_points": len(model.points),
        "median_us": float(np.median(t_ours)),
        "p99_us": float(np.percentile(t_ours, 99)),
        "p99_best_of_3_us": float(np.percentile(best_of_3, 99)),
        "compiled": ours.compiled,
        "python_median_us": float(np.median(t_python)),
        "python_p99_us": float(np.percentile(t_python, 99)),
        "python_ratio_median": float(np.median(t_python) / np.median(t_compiled)),
        "cvxpy_median_us": float(np.median(t_ref)),
        "cvxpy_p99_us": float(np.percentile(t_ref, 99)),
        # the same states, the two timed in turn (time_pairs)
        "ratio_median": float(np.median(t_ref) / np.median(t_mine)),
        "ratio_p99": float(np.percentile(t_ref, 99) / np.percentile(t_mine, 99)),
        "max_abs_diff_vs_cvxpy": worst,
    }


def short(report: EvaluationReport) -> dict:
    f, u = report.filtered, report.unfiltered
    out = {
        "collisions": (u.collision_rate, f.collision_rate),
        "goal": f.goal_rate,
        "timeout": f.timeout_rate,
        "reckless_repeat": (u.repeat_collision_rate, f.repeat_collision_rate),
        "agreement": f.agreement,
        "corrected": f.corrected_share,
        "time_ratio": f.time_to_goal_ratio,
    }
    if report.repeat is not None:
        out["repeat"] = (
            report.repeat.unfiltered.repeat_collision_rate,
            report.repeat.filtered.repeat_collision_rate,
        )
    return out


def closed_loop(report: EvaluationReport) -> dict:
    """The filter steps' latency in the evaluation's assisted episodes, per driver."""
    out = {"reckless": (report.filtered.latency_median_us, report.filtered.latency_p99_us)}
    if report.repeat is not None:
        r = report.repeat.filtered
        out["repeat"] = (r.latency_median_us, r.latency_p99_us)
    return out


def world_rows(
    name: str,
    seed: int,
    runs: int,
    episodes: int,
    steps: int,
    baseline_steps: int,
    closed_loop_episodes: int = 4,
) -> dict:
    world = casl.World.load(name)
    dataset = casl.scripted_dataset(world, n_runs=runs, seed=seed)
    t0 = time.perf_counter()
    result = casl.fit(dataset, casl.fit_config_for(dataset, world).config)
    fit_s = time.perf_counter() - t0
    lookahead = casl.fit(
        dataset, casl.fit_config_for(dataset, world, overrides={"barrier": "lookahead"}).config
    )
    no_frontier = casl.fit(
        dataset, casl.fit_config_for(dataset, world, overrides={"frontier": 0.0}).config
    )
    row = {
        "world": world.name,
        "seed": seed,
        "runs": len(dataset.demonstrations),
        "failures": len(dataset.failures),
        "settings": casl.fit_config_for(dataset).describe(),
        "centres": result.n_centers,
        "fit_s": fit_s,
        "contacts_blamed": float(np.mean(result.credit.contacts_blamed))
        if result.credit.contact_h.size
        else None,
        "latency": latency(result.model, dataset, steps, baseline_steps),
    }
    if episodes > 0:  # --episodes 0: the latency alone
        row["footprint"] = evaluate(result.model, world, episodes=episodes, seed=seed)
        row["latency"]["closed_loop"] = closed_loop(row["footprint"])
        row["footprint, no top speed"] = evaluate(
            result.model, world, episodes=episodes, seed=seed, filter_config=NO_TOP_SPEED
        )
        row["footprint, no frontier, level 0.5"] = evaluate(
            no_frontier.model, world, episodes=episodes, seed=seed, filter_config=BEFORE_FRONTIER
        )
        row["lookahead, former evaluation assist"] = evaluate(
            lookahead.model, world, episodes=episodes, seed=seed, filter_config=FORMER_EVALUATION
        )
        row["lookahead, former app assist"] = evaluate(
            lookahead.model, world, episodes=episodes, seed=seed, **FORMER_APP
        )
    elif closed_loop_episodes > 0:
        short_run = evaluate(result.model, world, episodes=closed_loop_episodes, seed=seed)
        row["latency"]["closed_loop"] = closed_loop(short_run)
    return row


def pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="*", default=DRIVEN_WORLDS)
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--baseline-steps", type=int, default=500)
    parser.add_argument("--closed-loop-episodes", type=int, default=4)
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    out = []
    print(
        f"{args.runs} scripted runs per world and seed, {args.episodes} episodes per driver and condition"
    )
    for name in args.worlds:
        for seed in args.seeds:
            row = world_rows(
                name,
                seed,
                args.runs,
                args.episodes,
                args.steps,
                args.baseline_steps,
                args.closed_loop_episodes,
            )
            out.append(row)
            print(
                f"\n{row['world']} seed {seed}: {row['runs']} runs ({row['failures']} crashes), {row['centres']} centres, "
                f"fit {row['fit_s']:.2f} s, contacts blamed {pct(row['contacts_blamed'])}; {row['settings']}"
            )
            print(
                f"  {'assist':38} {'collide w/o->with':>18} {'goal':>5} {'stuck':>6} {'repeat (reckless)':>18} {'repeat (repeat drv)':>20} {'agree':>6} {'corr.':>6} {'t/t0':>5}"
            )
            for key in [
                k
                for k in (
                    "footprint",
                    "footprint, no top speed",
                    "footprint, no frontier, level 0.5",
                    "lookahead, former evaluation assist",
                    "lookahead, former app assist",
                )
                if k in row
            ]:
                s = short(row[key])
                rep = s.get("repeat", (None, None))
                agree = "-" if s["agreement"] is None else f"{s['agreement']:.2f}"
                ratio = "-" if s["time_ratio"] is None else f"{s['time_ratio']:.2f}"
                print(
                    f"  {key:38} {pct(s['collisions'][0]):>8} -> {pct(s['collisions'][1]):>5} {pct(s['goal']):>5} {pct(s['timeout']):>6} "
                    f"{pct(s['reckless_repeat'][0]):>8} -> {pct(s['reckless_repeat'][1]):>5} {pct(rep[0]):>9} -> {pct(rep[1]):>5}   "
                    f"{agree:>6} {pct(s['corrected']):>6} {ratio:>5}"
                )
            lat = row["latency"]
            print(
                f"  filter step at {lat['centres']} centres, {lat['barrier_points']} barrier points: median {lat['median_us']:.1f} us, "
                f"p99 {lat['p99_us']:.1f} us (best of 3 per state: {lat['p99_best_of_3_us']:.1f} us); "
                f"{'compiled' if lat['compiled'] else 'NOT COMPILED'}; in Python: median "
                f"{lat['python_median_us']:.1f} us ({lat['python_ratio_median']:.1f}x), p99 "
                f"{lat['python_p99_us']:.1f} us; "
                f"cvxpy median {lat['cvxpy_median_us']:.0f} us ({lat['ratio_median']:.0f}x), "
                f"p99 {lat['cvxpy_p99_us']:.0f} us ({lat['ratio_p99']:.0f}x); max |du| vs cvxpy {lat['max_abs_diff_vs_cvxpy']:.1e}"
            )
            for driver, (median, p99) in lat.get("closed_loop", {}).items():
                if median is not None:
                    print(
                        f"  closed loop, {driver} driver: median {median:.1f} us, p99 {p99:.1f} us"
                    )
            limit = TARGETS.get(row["world"], (0.05, 0.9))
            checks = {
                "contacts blamed 100 %": row["contacts_blamed"] in (None, 1.0),
                "p99 <= 100 us": lat["p99_us"] <= 100,
                ">= 100x cvxpy (median)": lat["ratio_median"] >= 100,
            }
            if "footprint" in row:
                s = short(row["footprint"])
                checks |= {
                    "repeat 0 %": s["reckless_repeat"][1] == 0 and s.get("repeat", (0, 0))[1] == 0,
                    f"collisions <= {limit[0]:.0%}": s["collisions"][1] <= limit[0],
                    f"goal >= {limit[1]:.0%}": s["goal"] >= limit[1],
                }
            print(
                "  targets: "
                + ", ".join(f"{k} {'met' if v else 'NOT MET'}" for k, v in checks.items())
            )
    if args.json:

        def plain(v):
            return v.to_json_dict() if isinstance(v, EvaluationReport) else v

        with open(args.json, "w") as fh:
            json.dump([{k: plain(v) for k, v in r.items()} for r in out], fh, indent=1)


if __name__ == "__main__":
    main()
