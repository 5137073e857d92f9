"""Scripted drivers: deterministic, seeded people of different caution driving any world.

Each run plans a route from a start to the goal on a 5 cm grid over the floor (Dijkstra through
:mod:`scipy.sparse.csgraph`, with a penalty for coming closer than the style's margin), smooths
it, then follows it with a pure-pursuit controller in the :class:`casl.Simulator` (slowing near
obstacles), so the data is what the simulated chair really did (acceleration limits, exact
contact). A style sets how far from obstacles the route keeps and how fast the driver goes:

* ``careful``: 0.6-0.9 m of footprint clearance, 0.5-0.7 m/s;
* ``average``: 0.3-0.5 m, 0.7-0.9 m/s;
* ``daring``: 0.1-0.2 m, 0.9-1.2 m/s;
* ``crashing``: fails the way the paper's failed runs do, by not swerving at all (straight for the
  goal) or by swerving too late (a route planned as if the chair were 0.15-0.25 m narrower, which
  cuts a corner into an obstacle), tried in a random order; if both happen to miss everything,
  the driver looks away and swerves into the nearest obstacle. Every crashing run ends in a
  collision, stopped at the contact point.

A random smooth cost field (a few Gaussian bumps) bends each route a little differently, so runs
from one start pass obstacles on different sides. Rewards follow the paper's clearance rule
(:func:`casl.clearance_reward`: ``5 x`` the minimum footprint clearance [m] for a success, ``-0.5``
for a failure). :func:`scripted_dataset` is the ``casl.dataset/v1`` of the unicycle the learner,
the benchmarks and the app's demo data use. The same ``seed`` gives the same runs.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from casl.core.errors import InvalidConfig
from casl.core.kernel import Array
from casl.data.demonstrations import Dataset, Demonstration
from casl.data.world import Pose, World
from casl.simulation.sim import Simulator, WheelchairConfig

Style = Literal["careful", "average", "daring", "crashing"]
STYLES: tuple[Style, ...] = ("careful", "average", "daring", "crashing")


@dataclass(frozen=True)
class DriverStyle:
    """How one kind of driver drives: footprint clearance the route keeps [m], cruise speed
    [m/s]."""

    margin: tuple[float, float]
    speed: tuple[float, float]
    crashes: bool = False


STYLE_PARAMS: dict[Style, DriverStyle] = {
    "careful": DriverStyle(margin=(0.6, 0.9), speed=(0.5, 0.7)),
    "average": DriverStyle(margin=(0.3, 0.5), speed=(0.7, 0.9)),
    "daring": DriverStyle(margin=(0.1, 0.2), speed=(0.9, 1.2)),
    "crashing": DriverStyle(margin=(-0.25, -0.15), speed=(0.9, 1.2), crashes=True),
}

_GRID = 0.05  # [m] planning grid
_PURSUIT = 0.4  # [m] pure-pursuit look-ahead distance
_SLOW = (0.3, 2.0)  # near obstacles a driver slows to 0.3 m/s + 2/s x footprint clearance
START_ZONE = 0.5  # [m] a rated run is judged from this far from its start on
_TIME_LIMIT = 180.0  # [s] a scripted run that takes longer is a planning bug


# ---- planning --------------------------------------------------------------------------------


def _cost_field(world: World, rng: np.random.Generator, points: Array) -> Array:
    """A smooth random field in [0, 1] over the floor (six Gaussian bumps of ~1 m)."""
    xmin, xmax, ymin, ymax = world.bounds
    centres = rng.uniform([xmin, ymin], [xmax, ymax], (6, 2))
    d2 = np.sum((points[:, None, :] - centres[None]) ** 2, axis=2)
    field = np.exp(-d2 / (2 * 1.0**2)).sum(axis=1)
    return field / max(float(field.max()), 1e-12)


def plan_route(
    world: World,
    start: Sequence[float],
    goal: Sequence[float],
    *,
    margin: float,
    radius: float = 0.35,
    bend: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Array:
    """A smooth route ``(k, 2)`` from ``start`` to ``goal`` keeping a footprint clearance of about
    ``margin`` [m] (closer only where the start or goal forces it). ``margin < 0`` plans for a chair
    narrower than ``radius``, so the route cuts into obstacles. ``bend`` > 0 weights a random cost
    field from ``rng`` that makes the route differ from the shortest one."""
    xmin, xmax, ymin, ymax = world.bounds
    xs = np.arange(xmin + _GRID / 2, xmax, _GRID)
    ys = np.arange(ymin + _GRID / 2, ymax, _GRID)
    gx, gy = np.meshgrid(xs, ys)
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    fc = world.obstacle_distance(cells, radius)  # footprint clearance of each cell
    hard = min(margin, 0.02)  # never plan through cells closer than this
    start_fc = world.obstacle_distance([start], radius)[0]
    allowed = fc >= min(hard, start_fc)
    if margin > 0:
        penalty = 30.0 * (np.maximum(0.0, margin - fc) / margin) ** 2
    else:
        penalty = np.zeros(len(cells))
    cost = 1.0 + penalty
    if bend > 0:
        cost *= 1.0 + bend * _cost_field(world, rng or np.random.default_rng(0), cells)
    ny, nx = gx.shape
    index = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, weights = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = index[max(0, -dy) : ny - max(0, dy), max(0, -dx) : nx - max(0, dx)].ravel()
        b = index[max(0, dy) : ny - max(0, -dy), max(0, dx) : nx - max(0, -dx)].ravel()
        ok = allowed[a] & allowed[b]
        a, b = a[ok], b[ok]
        rows.append(a)
        cols.append(b)
        weights.append(_GRID * math.hypot(dx, dy) * 0.5 * (cost[a] + cost[b]))
    graph = sp.csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(nx * ny, nx * ny),
    )

    def nearest_allowed(p: Sequence[float]) -> int:
        d = np.where(allowed, np.hypot(cells[:, 0] - p[0], cells[:, 1] - p[1]), np.inf)
        return int(np.argmin(d))

    source, target = nearest_allowed(start), nearest_allowed(goal)
    dist, pred = dijkstra(graph, directed=False, indices=source, return_predecessors=True)
    if not np.isfinite(dist[target]):
        raise InvalidConfig(
            f"world {world.name!r}: no route from {list(start)} to the goal with margin {margin:.2f} m"
        )
    chain = [target]
    while chain[-1] != source:
        chain.append(int(pred[chain[-1]]))
    path = np.vstack([start, cells[chain[::-1]], goal])
    return _smooth(path)


def _smooth(path: Array, *, step: float = 0.1, window: int = 11) -> Array:
    """The grid path's staircase averaged away (two moving averages over ``window`` vertices, the
    ends kept), resampled every ``step`` metres."""
    if len(path) > window:
        kernel = np.ones(window) / window
        ends = path[[0, -1]]
        for _ in range(2):
            padded = np.vstack(
                [np.repeat(path[:1], window // 2, 0), path, np.repeat(path[-1:], window // 2, 0)]
            )
            path = np.column_stack(
                [np.convolve(padded[:, i], kernel, mode="valid") for i in range(2)]
            )
            path[[0, -1]] = ends
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    stations = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.column_stack([np.interp(stations, s, path[:, 0]), np.interp(stations, s, path[:, 1])])


# ---- driving ---------------------------------------------------------------------------------


def pursuit_command(
    state: Array, target: Array, speed: float, omega_max: float
) -> tuple[float, float]:
    """Pure pursuit toward ``target``: the arc through it, slowed so the turn rate stays in bounds;
    turns on the spot when the target is behind."""
    x, y, th = state
    dx, dy = target[0] - x, target[1] - y
    alpha = (math.atan2(dy, dx) - th + math.pi) % (2 * math.pi) - math.pi
    if abs(alpha) > 1.2:
        return 0.0, math.copysign(omega_max, alpha)
    curvature = 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-6)
    v = min(speed, 0.9 * omega_max / max(abs(curvature), 1e-9))
    return v, v * curvature


def follow(sim: Simulator, path: Array, speed: float, *, swerve_at: float | None = None) -> None:
    """Drive ``sim`` along ``path`` until the run ends. With ``swerve_at`` (a fraction of the
    route), turn there toward the nearest obstacle and keep going until contact."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    omega_max = sim.config.omega_max
    j = 0
    aim: Array | None = None
    while not sim.done:
        x = sim.state
        window = path[j : j + 20]
        j += int(np.argmin(np.hypot(window[:, 0] - x[0], window[:, 1] - x[1])))
        if swerve_at is not None and aim is None and s[j] >= swerve_at * s[-1]:
            aim = _nearest_obstacle_point(sim.world, x[:2])
        if aim is not None:
            target = aim
        else:
            station = min(s[j] + _PURSUIT, s[-1])
            target = np.array(
                [np.interp(station, s, path[:, 0]), np.interp(station, s, path[:, 1])]
            )
        cap = speed if aim is not None else _SLOW[0] + _SLOW[1] * max(sim.clearance, 0.0)
        sim.step(pursuit_command(x, target, min(speed, cap), omega_max))


def _nearest_obstacle_point(world: World, p: Array) -> Array:
    """A point just inside the obstacle (or floor edge, in an empty room) nearest to ``p``."""
    floor = not world.obstacles
    eps = 1e-4
    probe = p + np.array([[eps, 0], [-eps, 0], [0, eps], [0, -eps]])
    c = world.clearance(probe, floor=floor)
    grad = np.array([c[0] - c[1], c[2] - c[3]]) / (2 * eps)
    grad /= max(float(np.hypot(*grad)), 1e-12)
    return p - (world.clearance(p[None], floor=floor)[0] + 0.2) * grad


# ---- runs and datasets -----------------------------------------------------------------------


def scripted_runs(
    world: World,
    *,
    n_runs: int,
    seed: int,
    styles: Sequence[Style] = STYLES,
    config: WheelchairConfig | None = None,
    dt: float = 0.05,
    progress: Callable[[int, int], None] | None = None,
) -> list[Demonstration]:
    """``n_runs`` runs cycling through ``styles`` (and, every ``len(styles)`` runs, the world's
    starts), each a :class:`casl.Demonstration` of the unicycle with outcome, clearance, reward
    and label; ``metadata`` holds the style, the start and the route's parameters.
    ``progress(done, n_runs)`` is called after each run (the CLI's bar)."""
    if n_runs < 0:
        raise InvalidConfig(f"n_runs must be >= 0, got {n_runs}")
    unknown = [s for s in styles if s not in STYLE_PARAMS]
    if unknown or not styles:
        raise InvalidConfig(f"unknown styles {unknown}; choose from {list(STYLE_PARAMS)}")
    cfg = config or WheelchairConfig()
    keys = (world.model_dump_json(), cfg.model_dump_json(), float(dt))
    runs = []
    for i in range(n_runs):
        style = styles[i % len(styles)]
        start_index = (i // len(styles) + i % len(styles)) % len(world.starts)
        runs.append(_remembered_run(*keys, style, start_index, seed, i).model_copy(deep=True))
        if progress is not None:
            progress(i + 1, n_runs)
    return runs


@functools.lru_cache(maxsize=256)
def _remembered_run(
    world_json: str, config_json: str, dt: float, style: str, start_index: int, seed: int, i: int
) -> Demonstration:
    """Run ``i`` of :func:`scripted_runs`, computed once per process: each run depends only on
    these arguments (its own ``rng`` from ``[seed, i]``), and *Load example runs*, the tests and
    the benchmarks ask for the same runs many times (0.1-0.3 s a run; the caller copies it)."""
    world = World.model_validate_json(world_json)
    cfg = WheelchairConfig.model_validate_json(config_json)
    sim = Simulator(world, cfg, dt=dt, time_limit=_TIME_LIMIT)
    rng = np.random.default_rng([seed, i])
    return _one_run(
        sim, world, style, STYLE_PARAMS[style], start_index, rng, run_id=f"{style}-{i:03d}"
    )


def _one_run(
    sim: Simulator,
    world: World,
    style: str,
    params: DriverStyle,
    start_index: int,
    rng: np.random.Generator,
    *,
    run_id: str,
) -> Demonstration:
    radius = sim.config.radius
    for attempt in range(20):
        start = world.starts[start_index]
        pose = Pose(
            x=start.x + rng.normal(0.0, 0.1),
            y=start.y + rng.normal(0.0, 0.1),
            heading=start.heading + rng.normal(0.0, 0.2),
        )
        if world.obstacle_distance([[pose.x, pose.y]], radius)[0] < 0.02:
            continue
        margin = float(rng.uniform(*params.margin))
        speed = float(rng.uniform(*params.speed))
        bend = float(rng.uniform(0.0, 2.0))
        route = plan_route(
            world,
            (pose.x, pose.y),
            world.goal.center,
            margin=margin,
            radius=radius,
            bend=bend,
            rng=rng,
        )
        tries: list[tuple[str, Array, float | None]] = [("route", route, None)]
        if params.crashes:  # not swerving at all, swerving too late, or looking away: in turn
            straight = _smooth(np.array([[pose.x, pose.y], world.goal.center]))
            tries = [("straight", straight, None), ("corner", route, None)]
            if rng.uniform() < 0.5:
                tries.reverse()
            tries.append(("swerve", route, float(rng.uniform(0.2, 0.6))))
        for entry in tries:
            mode, path, swerve = entry
            sim.reset(pose)
            follow(sim, path, speed, swerve_at=swerve)
            if sim.outcome == "collision" or not params.crashes:
                break
        if sim.outcome == "collision" or (sim.outcome == "goal" and not params.crashes):
            return sim.to_demonstration(
                run_id,
                style=style,
                start=start_index,
                mode=mode,
                margin=margin,
                speed=speed,
                swerve=swerve,
                attempt=attempt,
            )
    raise InvalidConfig(
        f"world {world.name!r}: a {style} driver found no run from start {start_index} in 20 attempts"
    )


def scripted_dataset(
    world: World,
    *,
    n_runs: int = 12,
    seed: int = 0,
    styles: Sequence[Style] = STYLES,
    config: WheelchairConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Dataset:
    """:func:`scripted_runs` as a unicycle ``casl.dataset/v1`` dataset (the chair's dynamics)."""
    cfg = config or WheelchairConfig()
    runs = scripted_runs(
        world, n_runs=n_runs, seed=seed, styles=styles, config=cfg, progress=progress
    )
    return Dataset.model_validate(
        {
            "dynamics": "unicycle",
            "dynamics_params": cfg.dynamics().params(),
            "dt": (runs[0].dt if runs else None) or 0.05,
            "demonstrations": runs,
            "world": world.name,  # extra fields the format keeps
            "seed": seed,
        }
    )


def person_dataset(
    world: World,
    margin: float,
    *,
    n_runs: int = 12,
    seed: int = 0,
    config: WheelchairConfig | None = None,
) -> Dataset:
    """The runs of a simulated person whose margin is ``margin`` [m], rated by it
    (:func:`rated_by_margin`): of every four runs, two keep a little more room than the margin
    (routes planned for 1.1-1.8 times it), one slips closer (0.3-0.8 times it) and one crashes
    (the ``crashing`` style). The person drives at 0.6-0.9 m/s; starts cycle through the world's.
    The benchmark of margins carried to new worlds (``bench/transfer.py``) and its tests use it."""
    if not 0 < margin <= 2:
        raise InvalidConfig(f"margin must lie in (0, 2] m, got {margin}")
    kinds: list[tuple[str, DriverStyle]] = [
        ("comfortable", DriverStyle(margin=(1.1 * margin, 1.8 * margin), speed=(0.6, 0.9))),
        ("close", DriverStyle(margin=(0.3 * margin, 0.8 * margin), speed=(0.6, 0.9))),
        ("comfortable", DriverStyle(margin=(1.1 * margin, 1.8 * margin), speed=(0.6, 0.9))),
        ("crashing", STYLE_PARAMS["crashing"]),
    ]
    cfg = config or WheelchairConfig()
    sim = Simulator(world, cfg, dt=0.05, time_limit=_TIME_LIMIT)
    runs = []
    for i in range(n_runs):
        name, params = kinds[i % len(kinds)]
        start_index = (i // len(kinds) + i % len(kinds)) % len(world.starts)
        rng = np.random.default_rng([seed, i, 7])
        run_id = f"{world.name}-{name}-{i:03d}"  # one profile holds runs of several worlds
        runs.append(_one_run(sim, world, name, params, start_index, rng, run_id=run_id))
    dataset = Dataset.model_validate(
        {
            "dynamics": "unicycle",
            "dynamics_params": cfg.dynamics().params(),
            "dt": 0.05,
            "demonstrations": runs,
            "world": world.name,
            "seed": seed,
            "person_margin": margin,
        }
    )
    return rated_by_margin(dataset, world, margin)


def closest_approach(
    world: World, demo: Demonstration, radius: float, *, after: float = 0.0
) -> float:
    """The least footprint clearance [m] of a run: how close the chair's rim came to anything,
    once it was ``after`` [m] from where it started (the start is where it was put)."""
    xy = demo.states[:, :2]
    away = np.hypot(*(xy - xy[0]).T) >= after
    return float(np.min(world.obstacle_distance(xy[away] if away.any() else xy, radius)))


def rated_by_margin(
    dataset: Dataset,
    world: World,
    margin: float,
    *,
    too_close: float = 0.1,
    comfortable: float = 1.5,
) -> Dataset:
    """The runs as a simulated person with a known ``margin`` [m] rates them: a successful run
    whose chair came closer than ``margin`` to anything (once ``START_ZONE`` from its start,
    where the app put it) felt too close (``semisafe``, reward
    ``too_close``), any other felt comfortable (``safe``, ``comfortable``); failures keep theirs.

    So the person's ratings, not the run's geometry alone, set where their ``h`` rises: the
    benchmark of margins that carry to new worlds (``bench/transfer.py``) and its tests."""
    if not (0 <= too_close < comfortable):
        raise InvalidConfig("too_close must lie in [0, comfortable)")
    radius = float(dataset.dynamics_model().params().get("radius", 0.35))
    demos = []
    for d in dataset.demonstrations:
        if d.label != "failure":
            close = closest_approach(world, d, radius, after=START_ZONE) < margin
            label, reward = ("semisafe", too_close) if close else ("safe", comfortable)
            d = d.model_copy(update={"label": label, "reward": reward})
        demos.append(d)
    return dataset.model_copy(update={"demonstrations": demos})


__all__ = [
    "STYLES",
    "STYLE_PARAMS",
    "DriverStyle",
    "Style",
    "closest_approach",
    "follow",
    "person_dataset",
    "plan_route",
    "pursuit_command",
    "rated_by_margin",
    "scripted_dataset",
    "scripted_runs",
]
