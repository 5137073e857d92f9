"""The paper's preliminary-results setting (and two of it side by side, two obstacles), and a
robot arm's reach round an obstacle in 3-D, each generated deterministically from a seed.

A single integrator on the unit square, one round obstacle at (0.5, 0.4) of radius 0.1, a target
near (0.9, 0.8). Every run heads from a start toward the obstacle and swerves around it past a
waypoint at its side, as a person driving to the target would. Successful runs pass on both sides at
different clearances; failed (daring) runs swerve too late, touch the obstacle and stop at the
contact point, on the boundary, never inside. Rewards follow the paper's rule
(:func:`casl.data.rewards.clearance_reward`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casl.core.errors import InvalidConfig
from casl.core.kernel import Array
from casl.data.demonstrations import Dataset, Demonstration
from casl.data.rewards import clearance_reward

STARTS = np.array([[0.1, 0.1], [0.05, 0.6], [0.7, 0.05], [0.25, 0.05], [0.05, 0.35]])


@dataclass(frozen=True)
class PaperScenario:
    """Geometry and sampling of the paper scenario (unit square)."""

    obstacle_center: tuple[float, float] = (0.5, 0.4)
    obstacle_radius: float = 0.1
    goal: tuple[float, float] = (0.9, 0.8)
    speed: float = 0.25
    dt: float = 0.1
    bounds: tuple[float, float, float, float] = (0.0, 1.0, 0.0, 1.0)
    starts: tuple[tuple[float, float], ...] = tuple(map(tuple, STARTS.tolist()))

    def clearance(self, points: Array) -> Array:
        """Signed distance of points ``(k, 2)`` to the obstacle boundary (negative inside)."""
        return (
            np.linalg.norm(points - np.asarray(self.obstacle_center), axis=-1)
            - self.obstacle_radius
        )


def _smooth_path(corners: Array, step: float) -> Array:
    """The polyline through ``corners`` ``(c, d)`` with its corners cut (Chaikin), resampled every
    ``step``."""
    path = corners
    d = corners.shape[1]
    for _ in range(5):
        q = 0.75 * path[:-1] + 0.25 * path[1:]
        r = 0.25 * path[:-1] + 0.75 * path[1:]
        path = np.vstack([path[:1], np.column_stack([q, r]).reshape(-1, d), path[-1:]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    stations = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.column_stack([np.interp(stations, s, path[:, i]) for i in range(d)])


def _run(start: Array, sc: PaperScenario, side: float, offset: float, step: float) -> Array:
    """A run from ``start`` past the waypoint ``offset`` beyond the obstacle's edge on ``side``
    (+1 left, -1 right of the start-goal line) to the goal."""
    c, goal = np.asarray(sc.obstacle_center), np.asarray(sc.goal)
    direction = (goal - start) / np.linalg.norm(goal - start)
    normal = np.array([-direction[1], direction[0]]) * side
    waypoint = c + normal * (sc.obstacle_radius + offset)
    return _smooth_path(np.array([start, waypoint, goal]), step)


def _run_with_clearance(
    start: Array, sc: PaperScenario, side: float, clearance: float, step: float
) -> Array:
    """A run on ``side`` whose minimum clearance is ``clearance`` (bisection on the waypoint)."""
    lo, hi = 0.0, 2.0 * clearance + 0.2
    for _ in range(30):  # the clearance grows with the waypoint's offset
        mid = 0.5 * (lo + hi)
        if np.min(sc.clearance(_run(start, sc, side, mid, step))) < clearance:
            lo = mid
        else:
            hi = mid
    return _run(start, sc, side, hi, step)


def _failed_run(start: Array, sc: PaperScenario, side: float, offset: float, step: float) -> Array:
    """A run that swerves too late: its waypoint lies ``-offset`` inside the obstacle's edge. Corner
    cutting can make a shallow one miss, so the waypoint moves inward until the run touches."""
    for inward in np.linspace(offset, -sc.obstacle_radius, 8):
        path = _cut_at_contact(_run(start, sc, side, inward, step), sc)
        if path is not None:
            return path
    straight = _smooth_path(np.array([start, np.asarray(sc.obstacle_center)]), step)
    path = _cut_at_contact(straight, sc)
    if path is None:
        raise InvalidConfig("a start inside the obstacle cannot begin a run")
    return path


def _cut_at_contact(path: Array, sc: PaperScenario | ArmScenario) -> Array | None:
    """The path up to its first contact, ending exactly on the boundary; None if it never
    touches."""
    inside = np.flatnonzero(sc.clearance(path) <= 0)
    if len(inside) == 0 or inside[0] == 0:
        return None
    k = inside[0]
    a, b = path[k - 1], path[k]
    c, r = np.asarray(sc.obstacle_center), sc.obstacle_radius
    ab, ac = b - a, a - c  # first root s of |a + s (b - a) - c| = r
    qa, qb, qc = ab @ ab, 2 * ab @ ac, ac @ ac - r * r
    s = (-qb - np.sqrt(max(qb * qb - 4 * qa * qc, 0.0))) / (2 * qa)
    contact = a + np.clip(s, 0.0, 1.0) * ab
    contact = c + (contact - c) * (r / np.linalg.norm(contact - c))  # exactly on the boundary
    return np.vstack([path[:k], contact])


def _demonstration(run_id: str, path: Array, failed: bool, sc: PaperScenario) -> Demonstration:
    controls = np.vstack([np.diff(path, axis=0) / sc.dt, np.zeros((1, 2))])
    clearance = float(np.min(sc.clearance(path)))
    reward = clearance_reward(clearance, failed)
    return Demonstration(
        id=run_id,
        label=reward.label,
        reward=reward.reward,
        states=path,
        controls=controls,
        outcome="collision" if failed else "goal",
        metadata={"min_clearance": max(clearance, 0.0)},
    )


def paper_dataset(
    *, n_success: int = 8, n_failure: int = 6, seed: int = 0, scenario: PaperScenario | None = None
) -> Dataset:
    """The paper scenario's runs: ``n_success`` successes (alternating sides, clearances from 0.02
    to 0.3) and ``n_failure`` failures (swerving too late on either side, or not at all)."""
    sc = scenario or PaperScenario()
    rng = np.random.default_rng(seed)
    step = sc.speed * sc.dt
    starts = np.asarray(sc.starts, dtype=float)
    demos: list[Demonstration] = []
    for i, clearance in enumerate(np.linspace(0.02, 0.3, n_success)):
        start = starts[i % len(starts)] + rng.normal(0.0, 0.01, 2)
        side = 1.0 if i % 2 == 0 else -1.0
        path = _run_with_clearance(start, sc, side, clearance + rng.uniform(0.0, 0.01), step)
        demos.append(_demonstration(f"success-{i:02d}", path, False, sc))
    for k in range(n_failure):
        start = starts[k % len(starts)] + rng.normal(0.0, 0.01, 2)
        side = 1.0 if k % 2 == 0 else -1.0
        demos.append(
            _demonstration(
                f"failure-{k:02d}",
                _failed_run(start, sc, side, -rng.uniform(0.02, 0.1), step),
                True,
                sc,
            )
        )
    return Dataset(dynamics="single_integrator", dt=sc.dt, demonstrations=demos)


def two_obstacle_scenarios() -> tuple[PaperScenario, PaperScenario]:
    """Two obstacles on a 2 x 1 floor: the paper scenario and its mirror image across ``x = 1``
    (obstacles at (0.5, 0.4) and (1.5, 0.4), runs from both outer sides to goals 0.2 apart in
    the middle)."""
    a = PaperScenario()
    b = PaperScenario(
        obstacle_center=(2.0 - a.obstacle_center[0], a.obstacle_center[1]),
        goal=(2.0 - a.goal[0], a.goal[1]),
        bounds=(1.0, 2.0, 0.0, 1.0),
        starts=tuple((2.0 - x, y) for x, y in a.starts),
    )
    return a, b


def two_obstacle_dataset(*, n_success: int = 8, n_failure: int = 6, seed: int = 0) -> Dataset:
    """:func:`paper_dataset`'s runs round each obstacle of :func:`two_obstacle_scenarios` (ids
    ``left-`` and ``right-``); every run keeps clear of the other obstacle, so its rewards and
    contacts are its own scene's."""
    demos: list[Demonstration] = []
    scenes = two_obstacle_scenarios()
    for side, sc, other in (("left", scenes[0], scenes[1]), ("right", scenes[1], scenes[0])):
        part = paper_dataset(
            n_success=n_success,
            n_failure=n_failure,
            seed=seed if side == "left" else seed + 1,
            scenario=sc,
        )
        for d in part.demonstrations:
            if np.min(other.clearance(d.states)) <= 0.05:
                raise InvalidConfig(f"run {d.id} passes within 5 cm of the other obstacle")
            demos.append(d.model_copy(update={"id": f"{side}-{d.id}"}))
    return Dataset(dynamics="single_integrator", dt=scenes[0].dt, demonstrations=demos)


@dataclass(frozen=True)
class ArmScenario:
    """A robot arm's end-effector reaching round a round obstacle in 3-D [m], as the paper's
    authors record a Panda arm: a single integrator in ``R^3`` (``xdot = u``, the end-effector's
    velocity), runs from starts on one side of a ball to a goal on the other, passing it above,
    beside or below at chosen clearances; ``daring`` runs pass within ``daring_below``, failed
    ones touch the ball and stop at the contact (recorded in ``metadata["contact"]``, as a force
    sensor would)."""

    obstacle_center: tuple[float, float, float] = (0.45, 0.0, 0.3)
    obstacle_radius: float = 0.06
    goal: tuple[float, float, float] = (0.45, 0.32, 0.3)
    starts: tuple[tuple[float, float, float], ...] = (
        (0.38, -0.32, 0.22),
        (0.5, -0.3, 0.36),
        (0.42, -0.34, 0.32),
        (0.52, -0.32, 0.24),
    )
    speed: float = 0.25  # [m/s]
    dt: float = 0.025  # [s] 40 Hz
    daring_below: float = 0.03  # [m] a success closer than this is daring (semisafe)
    bounds: tuple[float, float, float, float, float, float] = (0.2, 0.7, -0.4, 0.4, 0.05, 0.55)

    def clearance(self, points: Array) -> Array:
        """Signed distance of points ``(k, 3)`` to the ball's surface (negative inside)."""
        return (
            np.linalg.norm(points - np.asarray(self.obstacle_center), axis=-1)
            - self.obstacle_radius
        )


def _arm_run(start: Array, sc: ArmScenario, angle: float, offset: float, step: float) -> Array:
    """From ``start`` past the point ``offset`` beyond the ball's surface in the direction at
    ``angle`` round the start-goal line (0: up), to the goal."""
    c, goal = np.asarray(sc.obstacle_center), np.asarray(sc.goal)
    axis = (goal - start) / np.linalg.norm(goal - start)
    up = np.array([0.0, 0.0, 1.0]) - axis[2] * axis
    up /= np.linalg.norm(up)
    side = np.cross(axis, up)
    normal = np.cos(angle) * up + np.sin(angle) * side
    return _smooth_path(np.array([start, c + normal * (sc.obstacle_radius + offset), goal]), step)


def _arm_clearance_run(
    start: Array, sc: ArmScenario, angle: float, clearance: float, step: float
) -> Array:
    """An arm run at ``angle`` whose least clearance is ``clearance`` (bisection on the offset)."""
    lo, hi = 0.0, 2.0 * clearance + 0.2
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if np.min(sc.clearance(_arm_run(start, sc, angle, mid, step))) < clearance:
            lo = mid
        else:
            hi = mid
    return _arm_run(start, sc, angle, hi, step)


def _arm_failed_run(
    start: Array, sc: ArmScenario, angle: float, inward: float, step: float
) -> Array:
    """An arm run that swerves too late, cut at its first contact with the ball."""
    for depth in np.linspace(inward, sc.obstacle_radius, 8):
        path = _cut_at_contact(_arm_run(start, sc, angle, -depth, step), sc)
        if path is not None:
            return path
    raise InvalidConfig("an arm run that never touches the ball cannot be a failure")


def arm_dataset(
    *,
    n_safe: int = 8,
    n_daring: int = 4,
    n_failure: int = 6,
    seed: int = 0,
    scenario: ArmScenario | None = None,
    dim: int = 3,
) -> Dataset:
    """The arm scenario's runs (:class:`ArmScenario`): ``n_safe`` safe runs (clearances 4-15
    cm), ``n_daring`` daring ones (0.5-2.5 cm, labelled ``semisafe``) and ``n_failure`` failed
    ones, each at its own angle round the start-goal line; rewards by the paper's rule
    (:func:`casl.data.rewards.clearance_reward`, daring below ``daring_below``), about 1,700
    samples with the defaults. ``dim > 3`` adds ``dim - 3`` coordinates to every state, each a
    slow wave along the run (a wrist's angles, say), to measure the same reach in ``R^dim``
    (``bench/fit_scaling.py``); the ball constrains the first three."""
    if not 3 <= dim <= 8:
        raise InvalidConfig(f"the arm scenario has 3 to 8 coordinates, got dim={dim}")
    sc = scenario or ArmScenario()
    rng = np.random.default_rng(seed)
    step = sc.speed * sc.dt
    starts = np.asarray(sc.starts, dtype=float)
    demos: list[Demonstration] = []

    def add(run_id: str, path: Array, failed: bool) -> None:
        clearance = float(np.min(sc.clearance(path)))
        reward = clearance_reward(clearance, failed, semisafe_below=sc.daring_below)
        metadata: dict[str, object] = {"min_clearance": max(clearance, 0.0)}
        t = np.linspace(0.0, 1.0, len(path))[:, None]
        path = np.hstack([path, 0.1 * np.sin(np.pi * t * np.arange(1, dim - 2))])
        if failed:
            metadata["contact"] = path[-1].tolist()
        controls = np.vstack([np.diff(path, axis=0) / sc.dt, np.zeros((1, dim))])
        demos.append(
            Demonstration(
                id=run_id,
                label=reward.label,
                reward=reward.reward,
                states=path,
                controls=controls,
                outcome="collision" if failed else "goal",
                metadata=metadata,
            )
        )

    kinds = [("safe", c) for c in np.linspace(0.04, 0.15, n_safe)] + [
        ("daring", c) for c in np.linspace(0.005, 0.025, n_daring)
    ]
    angles = np.linspace(-np.pi / 2, np.pi / 2, len(kinds)) + rng.normal(0.0, 0.05, len(kinds))
    for i, ((kind, clearance), angle) in enumerate(
        zip(kinds, rng.permutation(angles), strict=True)
    ):
        start = starts[i % len(starts)] + rng.normal(0.0, 0.01, 3)
        path = _arm_clearance_run(start, sc, float(angle), float(clearance), step)
        add(f"{kind}-{i:02d}", path, False)
    for k, angle in enumerate(np.linspace(-1.2, 1.2, n_failure) + rng.normal(0.0, 0.05, n_failure)):
        start = starts[k % len(starts)] + rng.normal(0.0, 0.01, 3)
        path = _arm_failed_run(start, sc, float(angle), rng.uniform(0.01, 0.04), step)
        add(f"failure-{k:02d}", path, True)
    return Dataset(dynamics="single_integrator", dt=sc.dt, demonstrations=demos)
