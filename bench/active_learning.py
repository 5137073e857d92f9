"""Random next runs against suggested ones (:func:`casl.suggest`), with a simulated person.

The person has a hidden comfort margin ``m`` [m] (uniform in 0.1-0.3 per seed). They drive a
route planned with their style's margin (:func:`casl.simulation.drivers.plan_route`, styles careful
/ average / daring drawn at random, the same sequence in both arms), followed by the pure-pursuit
driver of :mod:`casl.simulation.drivers`. If the run's closest approach ``c`` (footprint clearance)
is below ``m``, they crash with probability ``0.7 (m - c) / m``: the run is driven again, swerving
into the nearest obstacle where it came closest. They rank their successful runs by ``c`` and call
those with ``c < m`` too close (:func:`casl.ranking_rewards`). Their true unsafe set is the floor
within ``m`` of an obstacle or wall (``World.clearance < m``).

From the same 3 random runs, each arm adds runs up to ``--runs``:

* **random**: a random start (:func:`casl.assessment.evaluation.random_starts`), straight for the
goal;
* **suggested**: the first drive suggestion of :func:`casl.suggest` (after the refit), the route
  going through its target on the way from its start to the goal.

After every run: the fit (:func:`casl.fit_config_for`'s settings) and the IoU of ``{h < 0}`` with
the true unsafe set over the floor within 1 m of where any run went. At ``--checkpoints``: the
assist's repeat-collision rate (:func:`casl.assessment.evaluation.evaluate`'s repeat driver, with
the assist, ``--repeats`` episodes at the failures the model was shown; 0 with no failure). Writes
``active_learning.json``, ``active_learning.png`` (both curves, median and quartiles over the
seeds) and ``active_learning.md`` (the table) in ``--out``.

    PYTHONPATH=. python3 bench/active_learning.py --seeds 5 --runs 20 --out /tmp/al

Cases already in ``--out``'s ``active_learning.json`` are kept and not run again (an interrupted
bench resumes); it says so when it starts.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

import casl
from casl.assessment.evaluation import evaluate, random_starts
from casl.data.demonstrations import Dataset, Demonstration
from casl.data.rewards import ranking_rewards
from casl.data.world import Pose, World
from casl.simulation.drivers import STYLE_PARAMS, follow, plan_route
from casl.simulation.sim import Simulator, WheelchairConfig

STYLES = ("careful", "average", "daring")


class Person:
    """The simulated person of the module docstring."""

    def __init__(self, world: World, seed: int):
        self.world = world
        self.margin = float(np.random.default_rng([seed, 99]).uniform(0.1, 0.3))
        self.config = WheelchairConfig()
        self.sim = Simulator(world, self.config, dt=0.05, time_limit=180.0)

    def drive(
        self, start: Pose, via: tuple[float, float] | None, rng: np.random.Generator, run_id: str
    ) -> Demonstration:
        style = STYLE_PARAMS[STYLES[int(rng.integers(len(STYLES)))]]
        margin = float(rng.uniform(*style.margin))
        speed = float(rng.uniform(*style.speed))
        bend = float(rng.uniform(0.0, 1.0))
        r = self.config.radius
        goal = self.world.goal.center
        a = (start.x, start.y)
        if via is None:
            path = plan_route(self.world, a, goal, margin=margin, radius=r, bend=bend, rng=rng)
        else:
            first = plan_route(self.world, a, via, margin=margin, radius=r, bend=bend, rng=rng)
            second = plan_route(self.world, via, goal, margin=margin, radius=r, bend=bend, rng=rng)
            path = np.vstack([first, second[1:]])
        self.sim.reset(start)
        follow(self.sim, path, speed)
        c = self.sim.min_clearance
        crash = self.sim.outcome == "collision"
        if not crash and c < self.margin and rng.uniform() < 0.7 * (self.margin - c) / self.margin:
            # the closest moment of the run: swerve there
            states, _ = self.sim.trajectory()
            fc = self.world.obstacle_distance(states[:, :2], r)
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
            near = np.argmin(np.hypot(*(path - states[int(np.argmin(fc)), :2]).T))
            self.sim.reset(start)
            follow(self.sim, path, speed, swerve_at=max(0.0, (s[near] - 1.0) / s[-1]))
        return self.sim.to_demonstration(run_id, via=via)

    def rate(self, dataset: Dataset) -> Dataset:
        """Labels and rewards from their ranking by closest approach, ``c < m`` too close."""
        ok = sorted(dataset.successes, key=lambda d: d.metadata["min_clearance"])
        order = [d.id for d in ok]
        close = sum(d.metadata["min_clearance"] < self.margin for d in ok)
        given = ranking_rewards(
            order, [d.id for d in dataset.failures], comfortable_from=close if ok else None
        )
        rank = {run_id: i for i, run_id in enumerate(order)}
        return dataset.with_demonstrations(
            [
                d.model_copy(
                    update={
                        "label": given[d.id].label,
                        "reward": given[d.id].reward,
                        "rank": rank.get(d.id),
                    }
                )
                for d in dataset.demonstrations
            ]
        )


def floor_grid(world: World, step: float = 0.1) -> np.ndarray:
    xmin, xmax, ymin, ymax = world.bounds
    gx, gy = np.meshgrid(
        np.arange(xmin + step / 2, xmax, step), np.arange(ymin + step / 2, ymax, step)
    )
    return np.column_stack([gx.ravel(), gy.ravel()])


def near_runs(result: casl.FitResult, dataset: Dataset, g: np.ndarray) -> np.ndarray:
    """Which grid points lie within 1 m of where any run's rim went."""
    model = result.model
    pts = np.concatenate(
        [
            model.barrier_points(d.states)[:, model.points.learned].reshape(-1, 2)
            for d in dataset.demonstrations
        ]
    )
    return np.asarray(cKDTree(pts).query(g, distance_upper_bound=1.0)[0] <= 1.0)


def iou_over(learned: np.ndarray, truth: np.ndarray, region: np.ndarray) -> float:
    """The IoU of two sets of grid points (boolean masks) within ``region``."""
    a, b = learned & region, truth & region
    return float(np.sum(a & b) / max(int(np.sum(a | b)), 1))


def bits(mask: np.ndarray) -> str:
    return np.packbits(mask).tobytes().hex()


def unbits(text: str, n: int) -> np.ndarray:
    return np.unpackbits(np.frombuffer(bytes.fromhex(text), dtype=np.uint8))[:n].astype(bool)


def iou_fixed(result: casl.FitResult, world: World, margin: float, g: np.ndarray) -> float:
    """The same IoU over a region that does not move: the floor within 1 m of an obstacle (its
    inside included; the room's edges when it has none)."""
    near = world.clearance(g, floor=not world.obstacles) <= 1.0
    learned = result.model.h(g[near]) < 0
    truth = world.clearance(g[near]) < margin
    return float(np.sum(learned & truth) / max(int(np.sum(learned | truth)), 1))


def repeat_rate(model: casl.SafetyModel, world: World, seed: int, repeats: int) -> float:
    report = evaluate(model, world, episodes=1, seed=seed, repeat_episodes=repeats)
    return 0.0 if report.repeat is None else report.repeat.filtered.repeat_collision_rate


def one_arm(world: World, seed: int, arm: str, args: argparse.Namespace) -> dict[str, Any]:
    person = Person(world, seed)
    g = floor_grid(world)
    init_rng = np.random.default_rng([seed, 0])
    runs = [
        person.drive(random_starts(world, 1, init_rng)[0], None, init_rng, f"init-{i}")
        for i in range(3)
    ]
    base = casl.scripted_dataset(world, n_runs=0, seed=seed)
    style_rng = np.random.default_rng([seed, 1])  # the same styles in both arms
    start_rng = np.random.default_rng([seed, 2])
    curve: dict[str, Any] = {
        "n": [],
        "iou": [],
        "iou_fixed": [],
        "unsafe_bits": [],
        "near_bits": [],
        "failures": [],
        "repeat_n": [],
        "repeat": [],
    }
    timing: dict[str, list[float]] = {"fit": [], "suggest": []}
    while True:
        dataset = person.rate(base.with_demonstrations(runs))
        t0 = time.perf_counter()
        result = casl.fit(dataset, casl.fit_config_for(dataset, world).config)
        timing["fit"].append(time.perf_counter() - t0)
        n = len(runs)
        curve["n"].append(n)
        unsafe, near = result.model.h(g) < 0, near_runs(result, dataset, g)
        curve["iou"].append(iou_over(unsafe, world.clearance(g) < person.margin, near))
        curve["unsafe_bits"].append(bits(unsafe))
        curve["near_bits"].append(bits(near))
        curve["iou_fixed"].append(iou_fixed(result, world, person.margin, g))
        curve["failures"].append(len(dataset.failures))
        if n in args.checkpoints:
            curve["repeat_n"].append(n)
            curve["repeat"].append(repeat_rate(result.model, world, seed, args.repeats))
        if n >= args.runs:
            break
        if arm == "random":
            start, via = random_starts(world, 1, start_rng)[0], None
        else:
            t0 = time.perf_counter()
            best = casl.suggest(dataset, world, k=1, seed=seed, result=result, kinds=["drive"])[0]
            timing["suggest"].append(time.perf_counter() - t0)
            assert best.start is not None and best.target is not None
            start, via = best.start, best.target.center
        runs.append(person.drive(start, via, style_rng, f"{arm}-{n}"))
    return {
        "world": world.name,
        "seed": seed,
        "arm": arm,
        "margin": person.margin,
        **curve,
        "timing": timing,
    }


def shared_iou(cases: list[dict[str, Any]]) -> None:
    """Adds ``iou_shared`` to every case whose seed has both arms: the IoU over one region for
    both arms and every run count, the floor within 1 m of where the runs of either arm went by
    the end. Each arm's own region (``iou``) grows with where its own runs went, and most of it
    (the ring beyond the frontier, floor nobody drove) is ``h < 0`` by the fit's design: an arm
    that drives more distinct floor is judged on more of that ring (docs/suggest.md)."""
    for key in {(c["world"], c["seed"]) for c in cases}:
        arms = [c for c in cases if (c["world"], c["seed"]) == key and "near_bits" in c]
        if len(arms) < 2:
            continue
        world = World.load(key[0])
        g = floor_grid(world)
        region = np.logical_or.reduce([unbits(c["near_bits"][-1], len(g)) for c in arms])
        truth = world.clearance(g) < arms[0]["margin"]
        for c in arms:
            c["iou_shared"] = [iou_over(unbits(u, len(g)), truth, region) for u in c["unsafe_bits"]]


def runs_to_reach(sug: dict[str, Any], key: str, goal: float, zero_repeats: bool) -> float:
    """The first checkpoint at which the suggested arm has ``key`` >= ``goal`` (and, if asked, no
    repeat collision); inf if none."""
    iou = dict(zip(sug["n"], sug[key], strict=True))
    for n, rate in zip(sug["repeat_n"], sug["repeat"], strict=True):
        if iou[n] >= goal - 1e-9 and (rate == 0 or not zero_repeats):
            return float(n)
    return math.inf


def report(cases: list[dict[str, Any]], out: Path, final: int) -> str:
    head = (
        f"| world | seed | margin m | metric | random @3 | random @10 | random @{final} | "
        f"suggested @10 | suggested @{final} | suggested runs to reach random @{final} |"
    )
    lines = [head, "|" + "---|" * 10]
    summary = []
    for name in sorted({c["world"] for c in cases}):
        needed: dict[str, list[float]] = {"iou_shared": [], "iou": [], "iou_fixed": []}
        for seed in sorted({c["seed"] for c in cases if c["world"] == name}):
            arms = {c["arm"]: c for c in cases if c["world"] == name and c["seed"] == seed}
            if set(arms) != {"random", "suggested"}:
                continue
            rnd, sug = arms["random"], arms["suggested"]
            zero = rnd["repeat"][-1] == 0  # random's final quality includes 0 repeats if it had it
            for key in ("iou_shared", "iou", "iou_fixed", "repeat"):
                xs = "repeat_n" if key == "repeat" else "n"
                if key not in rnd or key not in sug:
                    continue
                r, s_ = (
                    dict(zip(rnd[xs], rnd[key], strict=True)),
                    dict(zip(sug[xs], sug[key], strict=True)),
                )
                cell = "-"
                if key != "repeat":
                    got = runs_to_reach(sug, key, r[final], zero)
                    needed[key].append(got)
                    cell = f"{got:g}"
                lines.append(
                    f"| {name} | {seed} | {rnd['margin']:.2f} | {key} | {r.get(3, float('nan')):.3f} | "
                    f"{r.get(10, float('nan')):.3f} | {r[final]:.3f} | {s_.get(10, float('nan')):.3f} | "
                    f"{s_[final]:.3f} | {cell} |"
                )
        for key, values in needed.items():
            if values:
                summary.append(
                    f"{name}, {key}: median runs for the suggested arm to reach random's quality at "
                    f"{final} runs (and 0 repeat collisions where random had 0): "
                    f"{float(np.median(values)):g} (per seed {values})"
                )
    text = "\n".join([*lines, "", *summary]) + "\n"
    (out / "active_learning.md").write_text(text)
    return text


def plot(cases: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    worlds = sorted({c["world"] for c in cases})
    rows = (
        (
            "n",
            "iou_shared",
            "IoU of {h < 0} with the true unsafe set, within 1 m of both arms' runs",
        ),
        ("n", "iou", "the same IoU within 1 m of the arm's own runs"),
        ("n", "iou_fixed", "the same IoU within 1 m of the obstacles"),
        ("repeat_n", "repeat", "assist's repeat-collision rate"),
    )
    fig, axes = plt.subplots(
        len(rows), len(worlds), figsize=(5.5 * len(worlds), 12.5), squeeze=False
    )
    for col, name in enumerate(worlds):
        for arm, colour in (("random", "#888888"), ("suggested", "#228276")):
            mine = [c for c in cases if c["world"] == name and c["arm"] == arm]
            if not mine:
                continue
            for row, (xs, ys, title) in enumerate(rows):
                n = mine[0][xs]
                y = np.array([c[ys] for c in mine if len(c.get(ys, ())) == len(n)])
                if not len(y):
                    continue
                ax = axes[row][col]
                ax.plot(
                    n,
                    np.median(y, axis=0),
                    color=colour,
                    label=f"{arm} ({len(y)} seeds)",
                    marker="o",
                )
                ax.fill_between(
                    n,
                    np.percentile(y, 25, axis=0),
                    np.percentile(y, 75, axis=0),
                    color=colour,
                    alpha=0.2,
                )
                ax.set_title(f"{name}: {title}", fontsize=9)
                ax.set_xlabel("runs")
                ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "active_learning.png", dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", nargs="+", default=["paper", "doorway"])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--checkpoints", type=int, nargs="+", default=[3, 5, 7, 10, 13, 16, 20])
    ap.add_argument("--repeats", type=int, default=10, help="repeat episodes per checkpoint")
    ap.add_argument("--out", default="bench_out")
    ap.add_argument("--plot-only", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    store = out / "active_learning.json"
    cases: list[dict[str, Any]] = json.loads(store.read_text()) if store.exists() else []
    if cases and not args.plot_only:  # a resumed bench reports cases of whatever code ran them
        print(
            f"resuming: {len(cases)} cases already in {store} are kept, not re-run "
            "(another --out, or delete the file, to run them all)",
            flush=True,
        )
    if not args.plot_only:
        done = {(c["world"], c["seed"], c["arm"]) for c in cases}
        for seed in range(args.seeds):
            for name in args.worlds:
                world = World.load(name)
                for arm in ("random", "suggested"):
                    if (name, seed, arm) in done:
                        continue
                    t0 = time.perf_counter()
                    case = one_arm(world, seed, arm, args)
                    cases.append(case)
                    store.write_text(json.dumps(cases))
                    print(
                        f"{name} seed {seed} {arm:9s} margin {case['margin']:.2f} "
                        f"IoU {' '.join(f'{v:.2f}' for v in case['iou'][::2])} "
                        f"repeat {case['repeat']} failures {case['failures'][-1]} "
                        f"({time.perf_counter() - t0:.0f} s)",
                        flush=True,
                    )
    shared_iou(cases)
    plot(cases, out)
    print(report(cases, out, args.runs))


if __name__ == "__main__":
    main()
