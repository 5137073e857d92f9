"""Closed-loop evaluation: does the assist stop repeat collisions without stopping the user?

Two scripted drivers, each driven twice from the same starts, without and with the assist
(:class:`casl.SafetyFilter` on the model, built as ``SafetyFilter(model)`` builds it unless a
:class:`casl.FilterConfig` is given: the app's assist), in the :class:`casl.Simulator` (fixed
``dt``, acceleration limits, exact contact). With the assist, each step's QP box is the inputs
the chair can reach this step (:meth:`Simulator.input_bounds`), so the simulator applies exactly
the filtered input.

* **reckless** (:func:`reckless_command`): full speed for the goal from random starts (a world
  start moved up to ``start_jitter`` metres, facing the goal give or take a little). It never
  slows for obstacles; the assist must get it there without a collision, and not stop it for good.
* **repeat** (:func:`repeat_starts`): from each failed run's start (the model's ``evidence``, or a
  dataset's failures), full speed straight at the place that run crashed: a person repeating the
  mistake. A *repeat collision* is one within ``repeat_radius`` (0.5 m) of a contact the assist
  was shown.

Reported per driver and condition (:class:`ConditionSummary`): collision, repeat-collision, goal
and time-out rates; time to goal (mean, median, and against the same start unassisted); minimum
footprint clearance; the shared-control figures (:mod:`casl.assessment.shared_control`: share of
steps corrected, agreement, mean correction); the share of infeasible filter steps; and the filter's
step latency (``h``, ``grad h`` and the solve, for one state: median and 99th percentile, us).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from casl.assessment.shared_control import SharedControlFigures, SharedControlTally
from casl.core.errors import InvalidConfig
from casl.core.kernel import Array
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.data.world import Pose, World
from casl.filter import FilterConfig, SafetyFilter
from casl.learner.rows import Barrier
from casl.simulation.sim import Simulator, WheelchairConfig

REPEAT_RADIUS = 0.5  # [m] a collision this near a contact the assist was shown repeats it


def reckless_command(
    state: Array, goal: Array, config: WheelchairConfig, *, gain: float = 3.0
) -> Array:
    """Full speed ahead, turning toward ``goal`` (proportional, saturated); on the spot if it is
    behind. Never slows for obstacles."""
    bearing = math.atan2(goal[1] - state[1], goal[0] - state[0])
    error = (bearing - state[2] + math.pi) % (2 * math.pi) - math.pi
    omega = min(max(gain * error, config.omega_min), config.omega_max)
    v = config.v_max if abs(error) < math.pi / 2 else 0.0
    return np.array([v, omega])


def random_starts(
    world: World,
    n: int,
    rng: np.random.Generator,
    *,
    radius: float = 0.35,
    start_jitter: float = 0.3,
) -> list[Pose]:
    """``n`` start poses: a random world start moved uniformly within ``start_jitter`` [m], facing
    the goal within about 0.15 rad; redrawn if the footprint would be within 5 cm of anything."""
    goal = np.asarray(world.goal.center)
    poses: list[Pose] = []
    while len(poses) < n:
        base = world.starts[int(rng.integers(len(world.starts)))]
        r, phi = start_jitter * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        x, y = base.x + r * math.cos(phi), base.y + r * math.sin(phi)
        if world.obstacle_distance([[x, y]], radius)[0] < 0.05 or world.in_goal([[x, y]])[0]:
            continue
        heading = math.atan2(goal[1] - y, goal[0] - x) + rng.normal(0.0, 0.15)
        poses.append(Pose(x=x, y=y, heading=heading))
    return poses


@dataclass(frozen=True)
class Failure:
    """A failed run the assist was shown: where it started and where it touched something."""

    start: Pose
    contact: tuple[float, float]


def failures_of(model: SafetyModel) -> list[Failure]:
    """The failed runs a model was fitted with (its ``evidence``; none for a ``v1`` file)."""
    shown = (model.info.get("evidence") or {}).get("failures") or []
    out = []
    for f in shown:
        x, y, *rest = f["start"]
        out.append(
            Failure(
                Pose(x=x, y=y, heading=rest[0] if rest else 0.0),
                (float(f["contact"][0]), float(f["contact"][1])),
            )
        )
    return out


def failures_in(dataset: Dataset, model: SafetyModel) -> list[Failure]:
    """The failed runs of ``dataset``, each with where it touched something as ``model``'s barrier
    points see it: what the repeat driver aims at when the failures come from a dataset rather
    than from the model file's evidence (:func:`failures_of`)."""
    barrier = Barrier(model.dynamics_model(), model.points)
    out = []
    for d in dataset.failures:
        start = d.states[0]
        heading = float(start[2]) if len(start) > 2 else 0.0
        contact = barrier.contact(d)
        out.append(
            Failure(
                Pose(x=float(start[0]), y=float(start[1]), heading=heading),
                (float(contact[0]), float(contact[1])),
            )
        )
    return out


def repeat_starts(
    world: World,
    failures: Sequence[Failure],
    n: int,
    rng: np.random.Generator,
    *,
    radius: float = 0.35,
    jitter: float = 0.1,
) -> list[tuple[Pose, Array]]:
    """``n`` repeats of the failures, in turn: each failure's start moved within ``jitter`` [m],
    facing the place it crashed, with that place as the target."""
    out: list[tuple[Pose, Array]] = []
    for i in range(n * 50):
        if len(out) == n or not failures:
            break
        f = failures[len(out) % len(failures)]
        r, phi = jitter * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        x, y = f.start.x + r * math.cos(phi), f.start.y + r * math.sin(phi)
        if i < n * 25 and world.obstacle_distance([[x, y]], radius)[0] < 0.02:
            continue
        if world.obstacle_distance([[x, y]], radius)[0] < 0:
            x, y = f.start.x, f.start.y
        target = np.asarray(f.contact)
        out.append((Pose(x=x, y=y, heading=math.atan2(target[1] - y, target[0] - x)), target))
    return out


@dataclass(frozen=True)
class EpisodeResult:
    """One episode: how it ended, when, how close it came, what the assist did."""

    start: Pose
    filtered: bool
    outcome: str | None  # "collision", "goal" or "timeout" (the time limit)
    time: float  # [s] simulated
    min_clearance: float  # [m] footprint clearance, worst moment
    contact: tuple[float, float] | None  # where it touched something
    repeat: bool  # a collision within REPEAT_RADIUS of a contact the assist was shown
    shared: SharedControlTally
    infeasible_steps: int
    latencies: Array  # [s] per filter step (empty without the filter)

    @property
    def steps(self) -> int:
        return self.shared.steps

    @property
    def mean_intervention(self) -> float:
        return self.shared.figures().mean_correction


def run_episode(
    sim: Simulator,
    start: Pose,
    *,
    safety_filter: SafetyFilter | None = None,
    target: Array | None = None,
    shown: Array | None = None,
) -> EpisodeResult:
    """Drive one episode from ``start`` flat out for ``target`` (default: the goal) until
    collision, goal or ``sim.time_limit``; ``shown``: contacts ``(f, 2)`` that make a collision a
    repeat."""
    sim.reset(start)
    aim = np.asarray(sim.world.goal.center) if target is None else np.asarray(target, dtype=float)
    config = sim.config
    tally = SharedControlTally()
    latencies: list[float] = []
    infeasible = 0
    clock = time.perf_counter
    while not sim.done:
        x = sim.state
        lo, hi = sim.input_bounds()
        nominal = np.minimum(np.maximum(reckless_command(x, aim, config), lo), hi)
        if safety_filter is not None:
            t0 = clock()
            result = safety_filter.filter(x, nominal, u_min=lo, u_max=hi)
            latencies.append(clock() - t0)
            u = result.u
            infeasible += not result.feasible
            tally.add(nominal, u, corrected=result.active)
        else:
            u = nominal
            tally.add(nominal, u, corrected=False)
        sim.step(u)
    contact = None if sim.contact is None else (float(sim.contact[0]), float(sim.contact[1]))
    repeat = bool(
        contact is not None
        and shown is not None
        and len(shown)
        and np.min(np.hypot(*(np.asarray(shown) - contact).T)) <= REPEAT_RADIUS
    )
    return EpisodeResult(
        start=start,
        filtered=safety_filter is not None,
        outcome=sim.outcome,
        time=sim.t,
        min_clearance=sim.min_clearance,
        contact=contact,
        repeat=repeat,
        shared=tally,
        infeasible_steps=infeasible,
        latencies=np.array(latencies),
    )


@dataclass(frozen=True)
class ConditionSummary:
    """Figures of one condition (with or without the assist) over all episodes of a driver."""

    filtered: bool
    episodes: int
    collision_rate: float
    repeat_collision_rate: float
    goal_rate: float
    timeout_rate: float
    time_to_goal_mean: float | None  # [s], over the episodes that reached the goal
    time_to_goal_median: float | None
    min_clearance: float  # [m] the worst episode's minimum
    min_clearance_mean: float  # [m] mean over episodes of their minimum
    mean_intervention: float  # mean |u - u_nominal| over all steps
    corrected_share: float  # share of steps the assist changed the command
    agreement: float | None  # 1 - |angle(asked, applied)| / pi, over the steps with a command
    infeasible_rate: float  # share of filter steps with no safe bounded input
    latency_median_us: float | None
    latency_p99_us: float | None
    time_to_goal_ratio: float | None = None  # mean assisted / unassisted time, same starts

    @classmethod
    def of(
        cls, episodes: list[EpisodeResult], unassisted: list[EpisodeResult] | None = None
    ) -> ConditionSummary:
        n = len(episodes)
        goal_times = [e.time for e in episodes if e.outcome == "goal"]
        latencies = np.concatenate([e.latencies for e in episodes]) if episodes else np.zeros(0)
        steps = sum(e.steps for e in episodes)
        tally = SharedControlTally()
        for e in episodes:
            tally.merge(e.shared)
        shared: SharedControlFigures = tally.figures()
        ratio = None
        if unassisted is not None:
            pairs = [
                (a.time, b.time)
                for a, b in zip(episodes, unassisted, strict=True)
                if a.outcome == b.outcome == "goal"
            ]
            ratio = float(np.mean([a / b for a, b in pairs])) if pairs else None
        return cls(
            filtered=bool(episodes and episodes[0].filtered),
            episodes=n,
            collision_rate=sum(e.outcome == "collision" for e in episodes) / n,
            repeat_collision_rate=sum(e.repeat for e in episodes) / n,
            goal_rate=sum(e.outcome == "goal" for e in episodes) / n,
            timeout_rate=sum(e.outcome == "timeout" for e in episodes) / n,
            time_to_goal_mean=float(np.mean(goal_times)) if goal_times else None,
            time_to_goal_median=float(np.median(goal_times)) if goal_times else None,
            min_clearance=float(min(e.min_clearance for e in episodes)),
            min_clearance_mean=float(np.mean([e.min_clearance for e in episodes])),
            mean_intervention=shared.mean_correction,
            corrected_share=shared.corrected_share,
            agreement=shared.agreement,
            infeasible_rate=float(sum(e.infeasible_steps for e in episodes) / max(steps, 1)),
            latency_median_us=float(np.median(latencies) * 1e6) if len(latencies) else None,
            latency_p99_us=float(np.percentile(latencies, 99) * 1e6) if len(latencies) else None,
            time_to_goal_ratio=ratio,
        )


@dataclass(frozen=True)
class DriverReport:
    """One driver's episodes in both conditions."""

    driver: str  # "reckless" or "repeat"
    episodes: int
    unfiltered: ConditionSummary
    filtered: ConditionSummary


@dataclass(frozen=True)
class EvaluationReport:
    """Both drivers of one evaluation, and how it was run."""

    world: str
    episodes: int
    seed: int
    alpha: float
    level: float
    weights: tuple[float, ...]
    dt: float
    time_limit: float
    unfiltered: ConditionSummary  # the reckless driver, unassisted
    filtered: ConditionSummary  # the reckless driver, assisted
    repeat: DriverReport | None = None  # None: the model was shown no failure
    shown_contacts: list[tuple[float, float]] = field(default_factory=list)
    top_speed: float | None = None  # [m/s] the assist's (casl.FilterConfig.braking); None: none
    compiled: bool = False  # the assist's step ran compiled (casl.filter.compiled), as timed

    def to_json_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), indent=1)

    def format(self) -> str:
        """A plain-text table of both drivers and conditions."""

        def pct(v: float | None) -> str:
            return "-" if v is None else f"{100 * v:.0f} %"

        def sec(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f} s"

        def us(v: float | None) -> str:
            return "-" if v is None else f"{v:.0f} us"

        def num(v: float | None, fmt: str = ".2f") -> str:
            return "-" if v is None else format(v, fmt)

        def rows(a: ConditionSummary, b: ConditionSummary) -> list[tuple[str, str, str]]:
            return [
                ("collisions", pct(a.collision_rate), pct(b.collision_rate)),
                ("repeat collisions", pct(a.repeat_collision_rate), pct(b.repeat_collision_rate)),
                ("reached goal", pct(a.goal_rate), pct(b.goal_rate)),
                ("timed out", pct(a.timeout_rate), pct(b.timeout_rate)),
                ("time to goal (mean)", sec(a.time_to_goal_mean), sec(b.time_to_goal_mean)),
                ("time to goal vs unassisted", "-", num(b.time_to_goal_ratio)),
                ("min clearance (worst)", f"{a.min_clearance:.3f} m", f"{b.min_clearance:.3f} m"),
                ("steps corrected", "-", pct(b.corrected_share)),
                ("agreement", "-", num(b.agreement)),
                (
                    "mean |u - u_nominal|",
                    f"{a.mean_intervention:.3f}",
                    f"{b.mean_intervention:.3f}",
                ),
                ("infeasible steps", "-", pct(b.infeasible_rate)),
                ("filter step (median)", "-", us(b.latency_median_us)),
                ("filter step (p99)", "-", us(b.latency_p99_us)),
            ]

        head = (
            f"{self.world}: seed {self.seed}; assist alpha {self.alpha:g}, level {self.level:g}, "
            f"weights {', '.join(f'{w:g}' for w in self.weights)}"
            + (f", top speed {self.top_speed:.2f} m/s" if self.top_speed is not None else "")
            + (", its step compiled" if self.compiled else ", its step in Python")
        )
        sections = [
            (f"reckless driver, {self.episodes} episodes", rows(self.unfiltered, self.filtered))
        ]
        if self.repeat is not None:
            r = self.repeat
            sections.append(
                (
                    f"repeat driver, {r.episodes} episodes at {len(self.shown_contacts)} shown contacts",
                    rows(r.unfiltered, r.filtered)[:4] + rows(r.unfiltered, r.filtered)[6:7],
                )
            )
        width = max(len(name) for _, table in sections for name, _, _ in table)
        lines = [head]
        for title, table in sections:
            lines += ["", title, f"{'':{width}}  {'no assist':>12}  {'assist':>12}"]
            lines += [f"{name:{width}}  {a:>12}  {b:>12}" for name, a, b in table]
        return "\n".join(lines)


def evaluate(
    model: SafetyModel,
    world: World,
    *,
    episodes: int = 100,
    seed: int = 0,
    filter_config: FilterConfig | None = None,
    alpha: float | None = None,
    level: float | None = None,
    weights: tuple[float, float] | None = None,
    config: WheelchairConfig | None = None,
    dt: float = 0.02,
    time_limit: float = 60.0,
    failures: Sequence[Failure] | None = None,
    repeat_episodes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> EvaluationReport:
    """Drive ``episodes`` reckless episodes and ``repeat_episodes`` (default: as many) repeats of
    the failures (default: the model's evidence) without and with the assist (module
    docstring). ``filter_config`` (and ``alpha``, ``level``, ``weights`` overrides) set the
    :class:`casl.SafetyFilter`; by default it is the app's assist. ``progress(done, total)`` is
    called after each episode (the CLI's bar)."""
    if episodes < 1:
        raise InvalidConfig(f"episodes must be at least 1, got {episodes}")
    if seed < 0:
        raise InvalidConfig(f"seed must be a non-negative integer, got {seed}")
    cfg = config or WheelchairConfig()
    sim = Simulator(world, cfg, dt=dt, time_limit=time_limit)
    safety_filter = SafetyFilter(
        model, sim.dynamics, config=filter_config, alpha=alpha, level=level, weights=weights
    )
    shown_failures = list(failures) if failures is not None else failures_of(model)
    shown = np.array([f.contact for f in shown_failures]).reshape(-1, 2)
    rng = np.random.default_rng(seed)
    starts = random_starts(world, episodes, rng, radius=cfg.radius)
    n = repeat_episodes if repeat_episodes is not None else episodes
    n = n if len(shown_failures) else 0
    done, total = 0, 2 * episodes + 2 * n

    def tick(result: EpisodeResult) -> EpisodeResult:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)
        return result

    plain = [tick(run_episode(sim, s, shown=shown)) for s in starts]
    guarded = [tick(run_episode(sim, s, safety_filter=safety_filter, shown=shown)) for s in starts]
    repeat = None
    if n > 0:
        repeats = repeat_starts(world, shown_failures, n, rng, radius=cfg.radius)
        sim_repeat = Simulator(world, cfg, dt=dt, time_limit=min(time_limit, 20.0))
        a = [tick(run_episode(sim_repeat, s, target=t, shown=shown)) for s, t in repeats]
        b = [
            tick(run_episode(sim_repeat, s, target=t, safety_filter=safety_filter, shown=shown))
            for s, t in repeats
        ]
        repeat = DriverReport(
            "repeat", len(repeats), ConditionSummary.of(a), ConditionSummary.of(b)
        )
    return EvaluationReport(
        world=world.name,
        episodes=episodes,
        seed=seed,
        alpha=safety_filter.alpha,
        level=safety_filter.level,
        weights=tuple(float(w) for w in safety_filter.weights),
        dt=dt,
        time_limit=time_limit,
        unfiltered=ConditionSummary.of(plain),
        filtered=ConditionSummary.of(guarded, plain),
        repeat=repeat,
        shown_contacts=[(float(x), float(y)) for x, y in shown],
        top_speed=safety_filter.top_speed,
        compiled=safety_filter.compiled,
    )


__all__ = [
    "REPEAT_RADIUS",
    "ConditionSummary",
    "DriverReport",
    "EpisodeResult",
    "EvaluationReport",
    "Failure",
    "evaluate",
    "failures_in",
    "failures_of",
    "random_starts",
    "reckless_command",
    "repeat_starts",
    "run_episode",
]
