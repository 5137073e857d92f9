"""From runs to the program's rows: the barrier points of every sample, merged onto cells.

Where ``h`` is read on a sample of state ``x``: at the learned barrier points
(:class:`casl.core.barrier.BarrierPoints`, the rim of the footprint for the wheelchair):

* samples of **successful** runs give every such point: the whole chair was there, safely; the
  last sample of one that reached the goal also gives the points the filter reads ahead of the
  chair (the footprint carried ahead, :func:`goal_ends`): the person stopped because the task
  was done, and the assist must let the chair go where they went;
* samples of **failed** runs give their *leading* points only, those on the half of the footprint
  facing the direction of travel (all of them for a single point): a chair that runs into
  something touches it with the part of its rim that moves toward it, and the trailing half
  passes over floor the chair has just covered;
* each failed run has one **contact**: the point where it touched something. A run that recorded
  it (``metadata["contact"]``, as the simulator, a chair with a bumper or an arm's force sensor
  do) gives it, for every dynamics; otherwise it is the foremost leading point of the last
  sample (the last point itself for a single point).

Merging (sampling-rate invariance): rows are one per occupied cell of side ``merge * sigma`` and
class (cells of ``d`` dimensions for points in ``R^d``), with the tightest reward in the cell; a
failure cell's slack is weighted by the failed runs that crossed it, each counted once, with its
largest time-to-end factor ``(p + 1) (t / T)^p``. The same runs recorded at 50 Hz or 10 Hz give
the same program.

By design, a merged lower bound ``h >= r_s`` holds at its cell's *mean point*, not at each of its
samples: a sample lies within ``merge * sigma * sqrt(d) / 2`` of that mean, where ``h`` may dip
below its reward (measured on the paper scenario, seeds 0-3: 2-6 % of the successful runs'
samples below their reward, by at most 0.034 for rewards of 0.1-1.5, none below ``h = 0``;
the arm scenario 4 %). The bound that matters to the assist, ``h >= 0`` on successful samples,
is what the tests check; ``merge=0`` gives one row per sample and the bound at every sample
(to within the 1e-3 of the kernel entries the program leaves out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from casl.core.barrier import BarrierPoints
from casl.core.dynamics import ControlAffine, Unicycle
from casl.core.errors import InvalidDemonstration
from casl.core.kernel import Array
from casl.data.demonstrations import Dataset, Demonstration, Label
from casl.learner.config import FitConfig


@dataclass(frozen=True)
class Barrier:
    """The robot's dynamics and the barrier points a fit reads (the learned ones) and gives its
    model (all of them): :class:`casl.core.barrier.BarrierPoints`."""

    dynamics: ControlAffine
    points: BarrierPoints

    @classmethod
    def of(cls, dataset: Dataset, config: FitConfig) -> Barrier:
        dyn = dataset.dynamics_model()
        if isinstance(dyn, Unicycle) and config.barrier == "footprint":
            return cls(dyn, BarrierPoints.footprint(dyn, config.footprint_points))
        return cls(dyn, BarrierPoints.default_for(dyn))

    @property
    def learned(self) -> BarrierPoints:
        return self.points.only_learned()

    def contact(self, demo: Demonstration) -> Array:
        """Where failed run ``demo`` touched something (module docstring): ``(d,)``."""
        recorded = demo.metadata.get("contact")
        # the look-ahead point is not where a chair's rim touches: there, the foremost point
        if recorded is not None and self.points.kind in ("footprint", "position"):
            point = np.asarray(recorded, dtype=float).reshape(-1)
            if point.shape != (self.points.dim,) or not np.all(np.isfinite(point)):
                raise InvalidDemonstration(
                    f"metadata.contact must be {self.points.dim} finite numbers, a point where "
                    f"h is read; got {recorded!r}",
                    demonstration=demo.id,
                    field="metadata.contact",
                )
            return point
        moving = demo.controls[np.abs(demo.controls[:, 0]) > 1e-9]
        last_control = moving[-1] if len(moving) else demo.controls[-1]
        return self.learned.foremost(self.dynamics, demo.states[-1], last_control)


@dataclass(frozen=True)
class Samples:
    """Barrier points of some runs' samples, flattened, with their velocities and bookkeeping."""

    points: Array  # (k, d)
    velocity: Array  # (k, d) pdot of the point under the recorded control
    reward: Array  # (k,)
    run: NDArray[np.int64]  # index of the run among those collected
    sample: NDArray[np.int64]  # index of the sample within its run
    time_share: Array  # (sample + 1) / n within its run

    @classmethod
    def empty(cls, dim: int = 2) -> Samples:
        z = np.zeros(0)
        return cls(
            np.zeros((0, dim)),
            np.zeros((0, dim)),
            z,
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            z,
        )

    def where(self, mask: NDArray[np.bool_]) -> Samples:
        return Samples(
            self.points[mask],
            self.velocity[mask],
            self.reward[mask],
            self.run[mask],
            self.sample[mask],
            self.time_share[mask],
        )

    def __len__(self) -> int:
        return len(self.reward)

    def concat(self, other: Samples) -> Samples:
        """These samples followed by ``other``'s (of the same runs)."""
        return Samples(
            *(
                np.concatenate([getattr(self, f), getattr(other, f)])
                for f in ("points", "velocity", "reward", "run", "sample", "time_share")
            )
        )


def collect(
    dataset: Dataset, barrier: Barrier, labels: tuple[Label, ...], *, leading_only: bool = False
) -> Samples:
    """The barrier points of every sample of the runs labelled ``labels`` (module docstring)."""
    demos = [d for d in dataset.demonstrations if d.label in labels]
    dim = barrier.points.dim
    if not demos:
        return Samples.empty(dim)
    states = np.concatenate([d.states for d in demos])
    controls = np.concatenate([d.controls for d in demos])
    counts = np.array([len(d) for d in demos])
    run = np.repeat(np.arange(len(demos)), counts)
    sample = np.arange(len(run)) - np.repeat(np.cumsum(counts) - counts, counts)
    learned = barrier.learned
    k = len(learned)
    keep = (
        learned.leading(states, controls) if leading_only else np.ones((len(states), k), dtype=bool)
    )
    keep = keep.reshape(-1)
    per_point = np.repeat  # every per-sample quantity, once per barrier point
    return Samples(
        points=learned.points(barrier.dynamics, states).reshape(-1, dim)[keep],
        velocity=learned.velocity(barrier.dynamics, states, controls).reshape(-1, dim)[keep],
        reward=per_point(np.repeat([d.reward for d in demos], counts), k)[keep],
        run=per_point(run, k)[keep],
        sample=per_point(sample, k)[keep],
        time_share=per_point((sample + 1) / np.repeat(counts, counts), k)[keep],
    )


def goal_ends(dataset: Dataset, barrier: Barrier) -> Samples:
    """The floor just ahead of where each successful run reached the goal: the barrier points the
    filter reads and the fit does not learn from (the footprint carried ahead), at the run's last
    sample, with the run's reward.

    The person stopped there because the task was done, not because the floor ahead is unsafe.
    The assist keeps ``h >= level`` on the footprint carried ahead, so without these the chair
    could not go where the runs went: on ``doorway`` it stopped 0.1 m short of the goal, and
    reached it only when driven too fast to brake (``docs/worlds.md``)."""
    ahead = ~barrier.points.learned
    demos = [d for d in dataset.demonstrations if d.label in ("safe", "semisafe")]
    ended = [i for i, d in enumerate(demos) if d.outcome == "goal"]
    if not ahead.any() or not ended:
        return Samples.empty(barrier.points.dim)
    anchors, rims = barrier.points.anchors[ahead], barrier.points.rims[ahead]
    states = np.array([demos[i].states[-1] for i in ended])
    controls = np.array([demos[i].controls[-1] for i in ended])
    k = len(anchors)
    points = barrier.dynamics.body_points(states, anchors) + rims
    velocity = barrier.dynamics.body_velocity(states, controls, anchors)
    last = np.array([len(demos[i]) - 1 for i in ended])
    return Samples(
        points=points.reshape(-1, barrier.points.dim),
        velocity=velocity.reshape(-1, barrier.points.dim),
        reward=np.repeat([demos[i].reward for i in ended], k),
        run=np.repeat(ended, k).astype(np.int64),
        sample=np.repeat(last, k).astype(np.int64),
        time_share=np.ones(len(ended) * k),
    )


@dataclass(frozen=True)
class Rows:
    """Constraint rows after merging, and for each sample the row it went into."""

    points: Array
    reward: Array
    velocity: Array
    weight: Array
    row_of_sample: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.reward)


def _codes(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    """One integer per row of ``keys (k, j)``, equal exactly when the rows are (a mixed radix:
    ``np.unique`` on rows sorts views of the rows, several times slower)."""
    keys = keys - keys.min(axis=0)
    if math.prod(int(c) + 1 for c in keys.max(axis=0)) >= 2**62:  # many dimensions: no radix
        return np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)
    code = np.zeros(len(keys), dtype=np.int64)
    for column in keys.T:
        code = code * (int(column.max()) + 1) + column
    return code


def _group(keys: NDArray[np.int64]) -> tuple[NDArray[np.int64], int]:
    if not len(keys):
        return np.zeros(0, np.int64), 0
    _, row = np.unique(_codes(keys), return_inverse=True)
    row = row.reshape(-1)
    return row, int(row.max()) + 1


def _mean_by(row: NDArray[np.int64], m: int, values: Array) -> Array:
    count = np.bincount(row, minlength=m)
    return (
        np.column_stack([np.bincount(row, weights=v, minlength=m) for v in values.T])
        / count[:, None]
    )


def merge_bounds(s: Samples, cell: float, *, upper: bool, time_weight: float = 0.0) -> Rows:
    """Bound rows, one per occupied cell (and reward, for the upper bounds of failures)."""
    factor = (time_weight + 1.0) * s.time_share**time_weight
    if cell <= 0 or len(s) == 0:
        return Rows(s.points, s.reward, s.velocity, factor, np.arange(len(s)))
    keys = np.floor(s.points / cell).astype(np.int64)
    if upper:
        keys = np.column_stack([keys, np.unique(s.reward, return_inverse=True)[1].reshape(-1)])
    row, m = _group(keys)
    reward = np.full(m, np.inf if upper else -np.inf)
    (np.minimum if upper else np.maximum).at(reward, row, s.reward)
    # Each run crossing a cell counts once there, with its largest time-to-end factor.
    pair, inverse = np.unique(row * (int(s.run.max()) + 1) + s.run, return_inverse=True)
    per_run = np.zeros(len(pair))
    np.maximum.at(per_run, inverse.reshape(-1), factor)
    weight = np.bincount(pair // (int(s.run.max()) + 1), weights=per_run, minlength=m).astype(float)
    return Rows(_mean_by(row, m, s.points), reward, _mean_by(row, m, s.velocity), weight, row)


def direction_bins(velocity: Array) -> NDArray[np.int64]:
    """A direction class per velocity ``(k, d)``: on the plane its octant; in ``R^d`` the
    dominant axis and its sign (``2 d`` classes)."""
    if velocity.shape[1] == 2:
        heading = np.arctan2(velocity[:, 1], velocity[:, 0])
        return np.floor((heading + np.pi) / (np.pi / 4)).astype(np.int64) % 8
    axis = np.argmax(np.abs(velocity), axis=1)
    sign = velocity[np.arange(len(velocity)), axis] > 0
    return (2 * axis + sign).astype(np.int64)


def merge_dynamics(s: Samples, cell: float) -> Rows:
    """Barrier-condition rows, one per cell and direction class, so that crossing runs keep
    theirs."""
    s = s.where(np.linalg.norm(s.velocity, axis=1) > 1e-12)
    if cell <= 0 or len(s) == 0:
        return Rows(s.points, s.reward, s.velocity, np.ones(len(s)), np.arange(len(s)))
    octant = direction_bins(s.velocity)
    row, m = _group(np.column_stack([np.floor(s.points / cell).astype(np.int64), octant]))
    return Rows(
        _mean_by(row, m, s.points), np.zeros(m), _mean_by(row, m, s.velocity), np.ones(m), row
    )


def contacts(dataset: Dataset, barrier: Barrier) -> tuple[Array, Array]:
    """``(points (f, d), rewards (f,))``: the contact of every failed run, in dataset order."""
    failed = dataset.failures
    if not failed:
        return np.zeros((0, barrier.points.dim)), np.zeros(0)
    return np.array([barrier.contact(d) for d in failed]), np.array([d.reward for d in failed])


__all__ = ["Barrier", "Rows", "Samples", "collect", "contacts", "merge_bounds", "merge_dynamics"]
