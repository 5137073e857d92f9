"""The repeat driver for the planar single integrator (the paper's system): does the assist stop
a person repeating a crash it was shown?

The wheelchair's drivers run in :class:`casl.Simulator` (:mod:`casl.assessment.evaluation`);
the single integrator needs no simulator: an input held for ``dt`` moves it exactly to ``x + dt
u``. From each failed run's start (moved up to ``jitter``), the driver goes flat out for the
place that run touched the obstacle, the fastest the input box allows in that direction, through
:class:`casl.SafetyFilter`, for ``time_limit`` seconds. A step whose segment ``x -> x + dt u``
touches an obstacle (round ones, given as ``((x, y), radius)``) is a collision, a *repeat* when
within ``REPEAT_RADIUS`` of a contact the assist was shown. The scenes are the paper scenario's
(:func:`casl.paper_dataset`) and two of it side by side
(:func:`casl.simulation.scenarios.two_obstacle_dataset`); ``bench/filter_latency.py --si``
prints the figures and ``tests/test_point_repeats.py`` holds them.

Give the filter the period it runs at (``FilterConfig(dt=...)``): at the paper's 10 Hz and the
box's full speed a step is about two kernel widths, and a condition kept only in continuous time
let 4 of 90 repeats through on the paper scenario (docs/scaling.md).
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


def flat_out(x: Array, target: Array, lo: Array, hi: Array) -> Array:
    """The fastest input inside the box ``[lo, hi]`` straight toward ``target`` (zero at it)."""
    direction = target - x
    scale = math.inf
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
    if safety_filter.dynamics.name != "single_integrator" or safety_filter.model.dim != 2:
        raise InvalidConfig("the point repeat driver drives the planar single integrator")
    if not (dt > 0 and math.isfinite(dt)):
        raise InvalidConfig(f"dt must be a positive number of seconds, got {dt}")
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


__all__ = ["Obstacle", "PointRepeatReport", "flat_out", "point_repeats", "segment_clearance"]
