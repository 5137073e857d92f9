"""Drivers for the planar single integrator (the paper's system): does the assist stop a person
repeating a crash it was shown, and still let a reckless one reach the goal?

The wheelchair's drivers run in :class:`casl.Simulator` (:mod:`casl.assessment.evaluation`);
the single integrator needs no simulator: an input held for ``dt`` moves it exactly to ``x + dt
u``. From each failed run's start (moved up to ``jitter``), the repeat driver
(:func:`point_repeats`) goes flat out for the place that run touched the obstacle, the fastest
the input box allows in that direction, through :class:`casl.SafetyFilter`, for ``time_limit``
seconds. A step whose segment ``x -> x + dt u``
touches an obstacle (round ones, given as ``((x, y), radius)``) is a collision, a *repeat* when
within ``REPEAT_RADIUS`` of a contact the assist was shown. The scenes are the paper scenario's
(:func:`casl.paper_dataset`) and two of it side by side
(:func:`casl.simulation.scenarios.two_obstacle_dataset`); ``bench/filter_si.py`` prints the
figures and ``tests/test_point_drivers.py`` holds them. The reckless driver
(:func:`point_reckless`) goes flat out for a goal from given starts, as fast as the box allows
but never past the goal in one step, and has reached it within ``tolerance``.

Give the filter the period it runs at (``FilterConfig(dt=...)``): held 0.2 s at the box's full
speed a step is about three kernel widths, and a condition kept only in continuous time let 12 of
18 repeats through on the paper scenario (docs/dynamics.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from casl.assessment.evaluation import REPEAT_RADIUS
from casl.core.errors import InvalidConfig
from casl.core.kernel import Array
from casl.data.demonstrations import Dataset
from casl.filter import SafetyFilter

Obstacle = tuple[tuple[float, float], float]  # ((x, y), radius)


@dataclass(frozen=True)
class PointRepeatReport:
    """The repeat driver's episodes with the assist (module docstring)."""

    episodes: int
    collisions: int
    repeat_collisions: int
    min_clearance: float  # the least over every episode of the segment's distance to an obstacle
    dt: float  # [s] the period each input was held for
    compiled: bool  # the filter's step ran compiled (casl.filter.compiled)
    latency_median_us: float
    latency_p99_us: float

    @property
    def repeat_rate(self) -> float:
        return self.repeat_collisions / self.episodes if self.episodes else 0.0


@dataclass(frozen=True)
class PointGoalReport:
    """The reckless driver's episodes with the assist."""

    episodes: int
    goals: int  # episodes that came within the tolerance of the goal
    collisions: int
    mean_time: float | None  # [s] over the episodes that reached the goal

    @property
    def goal_rate(self) -> float:
        return self.goals / self.episodes if self.episodes else 0.0


def segment_clearance(x: Array, step: Array, obstacles: Sequence[Obstacle]) -> float:
    """The least distance from the segment ``x -> x + step`` to the obstacles' edges (negative:
    it enters one)."""
    least = math.inf
    length2 = float(step @ step)
    for centre, radius in obstacles:
        c = np.asarray(centre, dtype=float)
        t = 0.0 if length2 == 0.0 else min(max(float((c - x) @ step) / length2, 0.0), 1.0)
        least = min(least, float(np.linalg.norm(x + t * step - c)) - radius)
    return least


def flat_out(
    x: Array, target: Array, lo: Array, hi: Array, *, arrive_in: float | None = None
) -> Array:
    """The fastest input inside the box ``[lo, hi]`` straight toward ``target`` (zero at it);
    with ``arrive_in`` [s], no faster than reaches the target in that time."""
    direction = target - x
    scale = math.inf if arrive_in is None else 1.0 / arrive_in
    for a, low, high in zip(direction.tolist(), lo.tolist(), hi.tolist(), strict=True):
        if a > 0.0:
            scale = min(scale, high / a)
        elif a < 0.0:
            scale = min(scale, low / a)
    return direction * (0.0 if math.isinf(scale) else max(scale, 0.0))


def point_repeats(
    safety_filter: SafetyFilter,
    dataset: Dataset,
    obstacles: Sequence[Obstacle],
    *,
    dt: float,
    per_failure: int = 3,
    jitter: float = 0.02,
    time_limit: float = 5.0,
    seed: int = 0,
) -> PointRepeatReport:
    """``per_failure`` repeats of each failed run of ``dataset`` (module docstring), each input
    held for ``dt`` [s], with ``safety_filter`` (a planar single integrator's)."""
    _check_driver(safety_filter, dt)
    rng = np.random.default_rng(seed)
    lo, hi = safety_filter.u_min, safety_filter.u_max
    shown = np.array([d.states[-1, :2] for d in dataset.failures]).reshape(-1, 2)
    episodes = collisions = repeats = 0
    least = math.inf
    latencies: list[float] = []
    clock = time.perf_counter
    for d in dataset.failures:
        start, target = d.states[0, :2], d.states[-1, :2]
        for _ in range(per_failure):
            r, phi = jitter * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
            x = start + r * np.array([math.cos(phi), math.sin(phi)])
            episodes += 1
            for _ in range(round(time_limit / dt)):
                nominal = flat_out(x, target, lo, hi)
                t0 = clock()
                u = safety_filter.filter(x, nominal).u
                latencies.append(clock() - t0)
                clearance = segment_clearance(x, dt * u, obstacles)
                least = min(least, clearance)
                if clearance <= 0.0:
                    collisions += 1
                    near = np.min(np.hypot(*(shown - (x + dt * u)).T)) <= REPEAT_RADIUS
                    repeats += bool(near)
                    break
                x = x + dt * u
    times = np.array(latencies) * 1e6
    return PointRepeatReport(
        episodes=episodes,
        collisions=collisions,
        repeat_collisions=repeats,
        min_clearance=least,
        dt=dt,
        compiled=safety_filter.compiled,
        latency_median_us=float(np.median(times)) if len(times) else math.nan,
        latency_p99_us=float(np.percentile(times, 99)) if len(times) else math.nan,
    )


def point_reckless(
    safety_filter: SafetyFilter,
    starts: Array,
    goal: Array,
    obstacles: Sequence[Obstacle],
    *,
    dt: float,
    tolerance: float = 0.05,
    time_limit: float = 10.0,
) -> PointGoalReport:
    """From each start ``(s, 2)`` flat out for ``goal`` (never past it in one step), each input
    held for ``dt`` [s], with ``safety_filter``, until the goal, a collision or ``time_limit``."""
    _check_driver(safety_filter, dt)
    lo, hi = safety_filter.u_min, safety_filter.u_max
    target = np.asarray(goal, dtype=float)
    goals = collisions = 0
    times: list[float] = []
    for start in np.asarray(starts, dtype=float):
        x = start.copy()
        for k in range(round(time_limit / dt)):
            if np.hypot(*(x - target)) <= tolerance:
                goals += 1
                times.append(k * dt)
                break
            u = safety_filter.filter(x, flat_out(x, target, lo, hi, arrive_in=dt)).u
            if segment_clearance(x, dt * u, obstacles) <= 0.0:
                collisions += 1
                break
            x = x + dt * u
    return PointGoalReport(
        episodes=len(starts),
        goals=goals,
        collisions=collisions,
        mean_time=float(np.mean(times)) if times else None,
    )


def _check_driver(safety_filter: SafetyFilter, dt: float) -> None:
    if safety_filter.dynamics.name != "single_integrator" or safety_filter.model.dim != 2:
        raise InvalidConfig("the point drivers drive the planar single integrator")
    if not (dt > 0 and math.isfinite(dt)):
        raise InvalidConfig(f"dt must be a positive number of seconds, got {dt}")


__all__ = [
    "Obstacle",
    "PointGoalReport",
    "PointRepeatReport",
    "flat_out",
    "point_reckless",
    "point_repeats",
    "segment_clearance",
]
