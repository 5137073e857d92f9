"""Closed-loop evaluation: does the learned filter stop repeat collisions without stopping the user?

A *reckless* nominal driver heads straight for the goal at full speed from random starts (a world
start moved up to ``start_jitter`` metres, facing the goal give or take a little). Every episode is
driven twice from the same start, without and with the :class:`casl.SafetyFilter`, in the
:class:`casl.Simulator` (fixed ``dt``, acceleration limits, exact contact). With the filter, each
step's QP box is the inputs the chair can reach this step (:meth:`Simulator.input_bounds`), so the
simulator applies exactly the filtered input.

Reported per condition (:class:`ConditionSummary`): collision, goal and time-out rates; time to
goal (mean and median over the episodes that arrived); minimum footprint clearance (worst episode,
and the mean of the episodes' minima); mean intervention ``|u - u_nominal|`` over all steps,
where ``u_nominal`` is the reckless command clipped to what the chair can reach (so only the
filter's own change counts); the share of infeasible filter steps; and the filter's step latency
(``h``, ``grad h`` and the solve, for one state: median and 99th percentile, microseconds).

Filter defaults, and why (measured on ``paper`` and ``doorway`` with models fitted from 48
scripted runs): ``level = 0.5`` keeps the chair in ``{h >= 0.5}`` rather than on the learned
boundary itself, because ``h`` lives on the look-ahead point while the footprint is a disc around
the axle, and the closest successful runs (``h >= 5 x 0.1 m``) pass within centimetres of contact:
at level 0 the filtered chair still grazed obstacles in 13-40 % of episodes. ``weights = (1,
0.02)`` makes turning cheaper than braking, so a driver aimed straight at an obstacle is steered
round it instead of being stopped in front of it (the classic CBF deadlock: 40 % time-outs on
``paper`` with unit weights). ``alpha = 2``: with ``alpha = 1`` one of three doorway datasets
still let 6-7 % of episodes clip the door frame; at 2 (and 3) none of 3 datasets x 3 start seeds
x 100 episodes collided on either world.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from casl.errors import InvalidConfig
from casl.filter import SafetyFilter
from casl.kernel import Array
from casl.model import SafetyModel
from casl.sim import Simulator, WheelchairConfig
from casl.world import Pose, World

DEFAULT_ALPHA = 2.0  # class-K gain; see the module docstring for the measurements behind it
DEFAULT_LEVEL = 0.5  # keep {h >= 0.5}: about 0.1 m of learned clearance under the paper's rewards
DEFAULT_WEIGHTS = (1.0, 0.02)  # a change of 1 rad/s in turn rate costs what 0.14 m/s of speed does


def reckless_command(state: Array, goal: Array, config: WheelchairConfig, *, gain: float = 3.0) -> Array:
    """Full speed ahead, turning toward ``goal`` (proportional, saturated); on the spot if it is
    behind. Never slows for obstacles."""
    bearing = math.atan2(goal[1] - state[1], goal[0] - state[0])
    error = (bearing - state[2] + math.pi) % (2 * math.pi) - math.pi
    omega = min(max(gain * error, config.omega_min), config.omega_max)
    v = config.v_max if abs(error) < math.pi / 2 else 0.0
    return np.array([v, omega])


def random_starts(world: World, n: int, rng: np.random.Generator, *, radius: float = 0.35, start_jitter: float = 0.3) -> list[Pose]:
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
class EpisodeResult:
    """One episode: how it ended, when, how close it came, how much the filter intervened."""

    start: Pose
    filtered: bool
    outcome: str | None  # "collision", "goal", or None (time limit)
    time: float  # [s] simulated
    min_clearance: float  # [m] footprint clearance, worst moment
    mean_intervention: float  # mean |u - u_nominal| over the steps
    steps: int
    infeasible_steps: int
    latencies: Array  # [s] per filter step (empty without the filter)


def run_episode(sim: Simulator, start: Pose, *, safety_filter: SafetyFilter | None = None) -> EpisodeResult:
    """Drive one reckless episode from ``start`` until collision, goal or ``sim.time_limit``."""
    sim.reset(start)
    goal = np.asarray(sim.world.goal.center)
    config = sim.config
    interventions: list[float] = []
    latencies: list[float] = []
    infeasible = 0
    clock = time.perf_counter
    while not sim.done:
        x = sim.state
        lo, hi = sim.input_bounds()
        nominal = np.minimum(np.maximum(reckless_command(x, goal, config), lo), hi)
        if safety_filter is not None:
            t0 = clock()
            result = safety_filter.filter(x, nominal, u_min=lo, u_max=hi)
            latencies.append(clock() - t0)
            u = result.u
            infeasible += not result.feasible
            interventions.append(float(np.hypot(*(u - nominal))))
        else:
            u = nominal
            interventions.append(0.0)
        sim.step(u)
    return EpisodeResult(
        start=start,
        filtered=safety_filter is not None,
        outcome=sim.outcome,
        time=sim.t,
        min_clearance=sim.min_clearance,
        mean_intervention=float(np.mean(interventions)) if interventions else 0.0,
        steps=len(interventions),
        infeasible_steps=infeasible,
        latencies=np.array(latencies),
    )


@dataclass(frozen=True)
class ConditionSummary:
    """Figures of one condition (with or without the filter) over all episodes."""

    filtered: bool
    episodes: int
    collision_rate: float
    goal_rate: float
    timeout_rate: float
    time_to_goal_mean: float | None  # [s], over the episodes that reached the goal
    time_to_goal_median: float | None
    min_clearance: float  # [m] the worst episode's minimum
    min_clearance_mean: float  # [m] mean over episodes of their minimum
    mean_intervention: float  # mean |u - u_nominal| over all steps
    infeasible_rate: float  # share of filter steps with no safe bounded input
    latency_median_us: float | None
    latency_p99_us: float | None

    @classmethod
    def of(cls, episodes: list[EpisodeResult]) -> ConditionSummary:
        n = len(episodes)
        goal_times = [e.time for e in episodes if e.outcome == "goal"]
        latencies = np.concatenate([e.latencies for e in episodes]) if episodes else np.zeros(0)
        steps = sum(e.steps for e in episodes)
        return cls(
            filtered=bool(episodes and episodes[0].filtered),
            episodes=n,
            collision_rate=sum(e.outcome == "collision" for e in episodes) / n,
            goal_rate=sum(e.outcome == "goal" for e in episodes) / n,
            timeout_rate=sum(e.outcome is None for e in episodes) / n,
            time_to_goal_mean=float(np.mean(goal_times)) if goal_times else None,
            time_to_goal_median=float(np.median(goal_times)) if goal_times else None,
            min_clearance=float(min(e.min_clearance for e in episodes)),
            min_clearance_mean=float(np.mean([e.min_clearance for e in episodes])),
            mean_intervention=float(sum(e.mean_intervention * e.steps for e in episodes) / max(steps, 1)),
            infeasible_rate=float(sum(e.infeasible_steps for e in episodes) / max(steps, 1)),
            latency_median_us=float(np.median(latencies) * 1e6) if len(latencies) else None,
            latency_p99_us=float(np.percentile(latencies, 99) * 1e6) if len(latencies) else None,
        )


@dataclass(frozen=True)
class EvaluationReport:
    """Both conditions of one evaluation, and how it was run."""

    world: str
    episodes: int
    seed: int
    alpha: float
    level: float
    weights: tuple[float, ...]
    dt: float
    time_limit: float
    unfiltered: ConditionSummary
    filtered: ConditionSummary

    def to_json_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), indent=1)

    def format(self) -> str:
        """A plain-text table of both conditions."""

        def pct(v: float) -> str:
            return f"{100 * v:.0f} %"

        def sec(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f} s"

        def us(v: float | None) -> str:
            return "-" if v is None else f"{v:.0f} us"

        rows = [
            ("collisions", pct(self.unfiltered.collision_rate), pct(self.filtered.collision_rate)),
            ("reached goal", pct(self.unfiltered.goal_rate), pct(self.filtered.goal_rate)),
            ("timed out", pct(self.unfiltered.timeout_rate), pct(self.filtered.timeout_rate)),
            ("time to goal (mean)", sec(self.unfiltered.time_to_goal_mean), sec(self.filtered.time_to_goal_mean)),
            ("time to goal (median)", sec(self.unfiltered.time_to_goal_median), sec(self.filtered.time_to_goal_median)),
            ("min clearance (worst)", f"{self.unfiltered.min_clearance:.3f} m", f"{self.filtered.min_clearance:.3f} m"),
            ("min clearance (mean)", f"{self.unfiltered.min_clearance_mean:.3f} m", f"{self.filtered.min_clearance_mean:.3f} m"),
            ("mean |u - u_nominal|", f"{self.unfiltered.mean_intervention:.3f}", f"{self.filtered.mean_intervention:.3f}"),
            ("infeasible steps", "-", pct(self.filtered.infeasible_rate)),
            ("filter step (median)", "-", us(self.filtered.latency_median_us)),
            ("filter step (p99)", "-", us(self.filtered.latency_p99_us)),
        ]
        head = (
            f"{self.world}: {self.episodes} reckless episodes, seed {self.seed}; filter alpha "
            f"{self.alpha:g}, level {self.level:g}, weights {', '.join(f'{w:g}' for w in self.weights)}"
        )
        width = max(len(r[0]) for r in rows)
        lines = [head, f"{'':{width}}  {'no filter':>12}  {'filter':>12}"]
        lines += [f"{name:{width}}  {a:>12}  {b:>12}" for name, a, b in rows]
        return "\n".join(lines)


def evaluate(
    model: SafetyModel,
    world: World,
    *,
    episodes: int = 100,
    seed: int = 0,
    alpha: float = DEFAULT_ALPHA,
    level: float = DEFAULT_LEVEL,
    weights: tuple[float, float] = DEFAULT_WEIGHTS,
    config: WheelchairConfig | None = None,
    dt: float = 0.02,
    time_limit: float = 60.0,
) -> EvaluationReport:
    """Drive ``episodes`` reckless episodes without and with the filter on ``model`` (module
    docstring); ``alpha``, ``level`` and ``weights`` configure the :class:`casl.SafetyFilter`."""
    if episodes < 1:
        raise InvalidConfig(f"episodes must be at least 1, got {episodes}")
    cfg = config or WheelchairConfig()
    sim = Simulator(world, cfg, dt=dt, time_limit=time_limit)
    safety_filter = SafetyFilter(model, sim.dynamics, alpha=alpha, level=level, weights=weights)
    starts = random_starts(world, episodes, np.random.default_rng(seed), radius=cfg.radius)
    plain = [run_episode(sim, s) for s in starts]
    guarded = [run_episode(sim, s, safety_filter=safety_filter) for s in starts]
    return EvaluationReport(
        world=world.name,
        episodes=episodes,
        seed=seed,
        alpha=alpha,
        level=level,
        weights=tuple(float(w) for w in weights),
        dt=dt,
        time_limit=time_limit,
        unfiltered=ConditionSummary.of(plain),
        filtered=ConditionSummary.of(guarded),
    )


__all__ = ["ConditionSummary", "EpisodeResult", "EvaluationReport", "evaluate", "random_starts", "reckless_command", "run_episode"]
