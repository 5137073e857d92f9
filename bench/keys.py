"""The assist under a person on the keys: random key presses, at the app's speed and flat out.

    python bench/keys.py [--worlds paper doorway cluttered tests/data/worlds/hallway.json
                                   tests/data/worlds/office.json tests/data/worlds/lobby.json]
                         [--speeds 0.6 1.0] [--episodes 10] [--seed 0] [--time-limit 40]

For each world: :func:`casl.scripted_dataset` (12 runs, seed 0, crashes included), fitted with
``casl.fit(dataset)``, and the assist ``casl.SafetyFilter(model)`` beside the same assist without
its top speed (``FilterConfig(braking=None)``, the default before it). The driver is a person
pressing keys at random: each key (forward, forward-left, forward-right, left, right, reverse,
forward three times as often as each of the others) is held for 0.3-2.5 s, then the next, from
every start of the world, ``--episodes`` episodes per start. A key maps to a command as the app
maps it, through the app's own tab (:class:`app.tabstate.TabState`: speed the *Top speed*
slider's fraction of the chair's fastest, turn 0.8 of the fastest, its 50 Hz step and the
chair's acceleration limits). Both assists see the same key presses.

Per world, slider setting and assist: collisions (and how many of them lie within 0.5 m of a
contact the model was shown: repeats), goals reached, *frozen* episodes (the chair stood still for
5 s or more while keys asked it to move, no input of the box meeting the rows), the share of
steps whose footprint (the learned rim) had ``h`` below 0 and below the assist's level, and the
share of steps the filter found no safe input. This is no target of an issue: it is how the
assist answers a person who drives about, which the evaluation's two drivers (straight for the
goal, straight at a crash) do not.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from bench_worlds import DRIVEN_WORLDS

import casl
from app.tabstate import TabState
from casl.assessment.evaluation import REPEAT_RADIUS, failures_of
from casl.filter import FilterConfig, SafetyFilter
from casl.simulation.sim import WheelchairConfig

FROZEN = 5.0  # [s] standing still while asked to move, with no safe input: frozen
KEYS = [(1, 0), (1, 1), (1, -1), (0, 1), (0, -1), (-1, 0), (1, 0), (1, 0)]


def episode(
    world: casl.World, model: casl.SafetyModel, assist: SafetyFilter, start: int, keys, fraction
):
    """One episode of ``keys`` (``(duration, (speed, turn))`` pairs, in turn) from ``start``,
    through the app's own tab (:class:`app.tabstate.TabState`: its key-to-command mapping, its
    loop's step and the assist within the chair's input bounds)."""
    state = TabState(time_limit=sum(d for d, _ in keys))
    state.change_world(world)
    state.set_start(start)
    state.speed_fraction = fraction
    state.set_filter(assist, "ready")
    state.set_assist(True)
    state.start_run()
    sim = state.sim
    assert sim is not None
    points, dynamics = model.points, model.dynamics_model()
    schedule = np.cumsum([d for d, _ in keys])
    rim_h, infeasible, still, frozen = [], 0, 0.0, False
    while not sim.done:
        command = keys[min(int(np.searchsorted(schedule, sim.t, side="right")), len(keys) - 1)][1]
        footprint = points.points(dynamics, sim.state[None])[0][points.learned]
        rim_h.append(float(model.h(footprint).min()))
        moving = abs(sim.velocity[0]) >= 0.01
        report = state.step(command, trail=False)
        assert report is not None and report.filter_result is not None
        feasible = report.filter_result.feasible
        infeasible += not feasible
        still = still + sim.dt if not feasible and not moving and command != (0, 0) else 0.0
        frozen |= still >= FROZEN
    return sim, np.array(rim_h), infeasible, frozen


def world_rows(name: str, speeds, episodes: int, seed: int, time_limit: float) -> list[dict]:
    world = casl.World.load(name)
    dataset = casl.scripted_dataset(world, n_runs=12, seed=0)
    model = casl.fit(dataset, casl.fit_config_for(dataset, world).config).model
    shown = np.array([f.contact for f in failures_of(model)]).reshape(-1, 2)
    assists = {
        "default": SafetyFilter(model),
        "no top speed": SafetyFilter(model, config=FilterConfig(braking=None)),
    }
    rows = []
    for fraction in speeds:
        for label, assist in assists.items():
            rng = np.random.default_rng(seed)
            tally = dict(n=0, collisions=0, repeats=0, goals=0, frozen=0, steps=0)
            below0 = below_level = infeasible = 0
            for start in range(len(world.starts)):
                for _ in range(episodes):
                    keys, total = [], 0.0
                    while total < time_limit:
                        held = float(rng.uniform(0.3, 2.5))
                        keys.append((held, KEYS[int(rng.integers(len(KEYS)))]))
                        total += held
                    sim, rim_h, bad, frozen = episode(world, model, assist, start, keys, fraction)
                    tally["n"] += 1
                    tally["steps"] += len(rim_h)
                    tally["goals"] += sim.outcome == "goal"
                    tally["frozen"] += frozen
                    if sim.outcome == "collision":
                        tally["collisions"] += 1
                        if len(shown):
                            d = np.hypot(*(shown - sim.contact).T).min()
                            tally["repeats"] += d <= REPEAT_RADIUS
                    below0 += int(np.sum(rim_h < 0))
                    below_level += int(np.sum(rim_h < assist.level))
                    infeasible += bad
            steps = max(tally["steps"], 1)
            rows.append(
                dict(
                    world=world.name,
                    speed=fraction * WheelchairConfig().v_max,
                    assist=label,
                    top_speed=assist.top_speed,
                    **tally,
                    below_0=below0 / steps,
                    below_level=below_level / steps,
                    infeasible=infeasible / steps,
                )
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="*", default=DRIVEN_WORLDS)
    parser.add_argument("--speeds", nargs="*", type=float, default=[0.6, 1.0])
    parser.add_argument("--episodes", type=int, default=10, help="episodes per start")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-limit", type=float, default=40.0, help="seconds per episode")
    args = parser.parse_args()
    if not (math.isfinite(args.time_limit) and args.time_limit > 0) or args.episodes < 1:
        parser.error("--time-limit must be a positive number of seconds, --episodes at least 1")
    print(
        f"{'world':10} {'asks':>9} {'assist':13} {'collisions (repeats)':>21} {'goals':>6} "
        f"{'frozen':>7} {'rim h<0':>8} {'h<level':>8} {'no safe input':>14}"
    )
    for name in args.worlds:
        for r in world_rows(name, args.speeds, args.episodes, args.seed, args.time_limit):
            n = r["n"]
            print(
                f"{r['world']:10} {r['speed']:5.2f} m/s {r['assist']:13} "
                f"{r['collisions']:>4}/{n} ({r['repeats']}){'':>8} {r['goals']:>3}/{n} "
                f"{r['frozen']:>3}/{n} {100 * r['below_0']:7.2f}% {100 * r['below_level']:7.2f}% "
                f"{100 * r['infeasible']:13.2f}%",
                flush=True,
            )


if __name__ == "__main__":
    main()
