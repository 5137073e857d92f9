"""What to drive or rate next so that each run teaches the most: :func:`suggest`.

Three kinds of :class:`Suggestion`, each with a reason in words and a score in ``[0, 1]``:

* **drive**: a start pose (heading included) and a target region. Targets are floor points the
  chair's footprint fits on with 0.2 m to spare (close to something, never scraping it), in the
  part of the floor connected to the world's starts, not in the goal, scored
  ``s(g) = near(g) * (0.2 e^-k(g) + u(g) / max u) / 1.2 * exp(-(h(g) / 0.5)^2)``, raised to at
  least ``near(g) * 0.8 exp(-(h(c) / 0.25)^2) e^-(k(g) - 1)`` within ``sigma`` of a failed run's
  sample whose blame is ambiguous (``|h(c)| < 0.25``), with ``near(g) = exp(-fc / 0.6 m)`` for the
  footprint clearance ``fc`` and ``k(g)`` the runs that came within ``sigma``
  (:meth:`casl.Uncertainty.covering`): the runs that teach are those that pass close to
  something where ``h`` is near 0 and uncertain (:mod:`casl.uncertainty`), or where nobody went
  yet; floor many runs agree on teaches nothing more, however close to 0 its ``h`` is. Targets
  at least 1.5 m apart; the start is 2.5-4 m away, on free floor (footprint clear by 0.1 m) at
  least 1 m outside the goal, with a straight clear line to the target (not through the goal) if
  there is one, preferring floor no run has been near (the way to the target teaches too: the
  map is wrong wherever nobody has driven), then 0.3 m round the footprint; its heading faces
  the target.
* **compare**: two successful runs whose rewards are about equal (``|r_a - r_b| <= 0.15 span``,
  ``span`` the range of the successful runs' rewards: farther apart, the ratings already say which
  felt safer) and that passed the same floor (share of each one's points within ``sigma`` of the
  other's): "which felt safer?", answers A / B / about the same. The score is
  ``overlap * exp(-|r_a - r_b| / (0.15 span))``.
* **rate**: a successful run the person has not rated (``rank`` is None) on which ``h`` rests on its
  bound (``h - r < 0.05`` over a share of its points, the score): its rating moves ``h`` there.

Deterministic for a ``seed`` (it shifts the target grid). Without runs, or when the fit fails,
the drive suggestions come from the world alone (near obstacles, ``h`` unknown) and say why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict
from scipy import ndimage
from scipy.spatial import cKDTree

from casl.active.uncertainty import Measure, uncertainty_of
from casl.core.errors import CaslError, InvalidConfig, NoSuggestion, WorldMismatch
from casl.core.kernel import Array
from casl.core.margin_model import MarginModel
from casl.data.demonstrations import Dataset
from casl.data.world import Pose, World
from casl.learner import FitResult, fit, fit_config_for
from casl.simulation.sim import WheelchairConfig

SUGGESTIONS_FORMAT = "casl.suggestions/v1"
SuggestionKind = Literal["drive", "compare", "rate"]
KINDS: tuple[SuggestionKind, ...] = ("drive", "compare", "rate")
SUGGEST_MEASURE: Measure = "coverage"  # the measured choice (docs/suggest.md)
QUESTION = "Which felt safer?"
ANSWERS = ("A", "B", "about the same")
TARGET_RADIUS = 0.4  # [m] the target region
_STEP = 0.25  # [m] target grid
_CELL = 0.1  # [m] reachability grid
_APART = 1.5  # [m] between two drive targets
_NEAR = 0.6  # [m] footprint clearance scale of near(g)
_CLOSE = 0.15  # rewards within this share of their range are "close": an answer can order them
_START = (2.5, 4.0)  # [m] start distance from the target (a longer way over new floor)
_TARGET_GAP = 0.2  # [m] a target's footprint clearance: close, never scraping (crashes cost)
_GOAL_GAP = 1.0  # [m] a start is this much farther from the goal than its edge
_START_ROOM = 0.3  # [m] footprint clearance a start prefers: room round the chair to set off


class Region(BaseModel):
    """A round target region on the floor [m]."""

    model_config = ConfigDict(frozen=True)
    center: tuple[float, float]
    radius: float


class Suggestion(BaseModel):
    """One thing to do next (module docstring): ``drive`` has ``start`` and ``target``;
    ``compare`` has two ``runs`` (A, B), ``question`` and ``answers``; ``rate`` one run."""

    model_config = ConfigDict(frozen=True)
    kind: SuggestionKind
    reason: str
    score: float
    start: Pose | None = None
    target: Region | None = None
    runs: tuple[str, ...] = ()
    question: str | None = None
    answers: tuple[str, ...] = ()


def check_world(dataset: Dataset, world: World) -> None:
    """Refuse a world the runs were not driven in: the dataset names another, or its runs leave
    the world's floor."""
    named = (dataset.model_extra or {}).get("world")
    if isinstance(named, str) and named != world.name:
        raise WorldMismatch(
            f"the dataset's runs were driven in world {named!r}, not {world.name!r}; "
            f"pass --world {named}"
        )
    if dataset.demonstrations and dataset.dynamics != "unicycle":
        raise WorldMismatch(
            f"the dataset's runs are of a {dataset.dynamics}, not the wheelchair of world "
            f"{world.name!r}"
        )
    if dataset.demonstrations:
        xy = np.concatenate([d.states[:, :2] for d in dataset.demonstrations])
        off = float(np.mean(world.clearance(xy) < -0.05))
        if off > 0.05:
            raise WorldMismatch(
                f"{100 * off:.0f} % of the runs' positions lie off the floor or inside obstacles "
                f"of world {world.name!r}: they were driven in another world"
            )


def suggest(
    dataset: Dataset,
    world: World,
    k: int = 3,
    seed: int = 0,
    *,
    result: FitResult | None = None,
    kinds: Sequence[SuggestionKind] = KINDS,
    measure: Measure = SUGGEST_MEASURE,
    answered: Collection[tuple[str, str]] = (),
    radius: float | None = None,
) -> list[Suggestion]:
    """Up to ``k`` suggestions, best first (module docstring). ``result``: the fit of ``dataset``
    if already done (else it is fitted with :func:`casl.fit_config_for`'s settings);
    ``answered``: pairs of run ids already compared; ``radius``: the chair's footprint [m]."""
    if k < 1:
        raise InvalidConfig(f"k must be at least 1, got {k}")
    unknown = [kind for kind in kinds if kind not in KINDS]
    if unknown or not kinds:
        raise InvalidConfig(f"unknown suggestion kinds {unknown}; choose from {list(KINDS)}")
    check_world(dataset, world)
    r = radius if radius is not None else float(dataset.dynamics_params.get("radius", 0))
    r = r or WheelchairConfig().radius
    why_not = ""
    if result is not None and isinstance(result.model, MarginModel):
        result = None  # suggestions read where the floor's h is unsure: fitted below
    if result is None and dataset.demonstrations:
        try:
            # What to drive next is where this floor's own h is unsure, so the suggestions
            # read a floor fit even for a profile whose h is its margins (docs/margins.md).
            config = fit_config_for(dataset, world).config.model_copy(update={"space": "floor"})
            result = fit(dataset, config)
        except CaslError as exc:
            why_not = f"the map could not be fitted ({exc})"
    elif result is None:
        why_not = "there are no runs yet"
    out: list[Suggestion] = []
    if "drive" in kinds:
        out += _drives(dataset, world, result, k, seed, measure, r, why_not)
    if result is not None and "compare" in kinds:
        out += _compares(dataset, result, set(map(frozenset, answered)))
    if result is not None and "rate" in kinds:
        out += _rates(dataset, result)
    if not out:
        raise NoSuggestion(_nothing(dataset, kinds, why_not))
    out.sort(key=lambda s: (-s.score, KINDS.index(s.kind)))
    best = out[:k]
    drives = [s for s in out if s.kind == "drive"]
    if drives and all(s.kind != "drive" for s in best):
        best[-1] = drives[0]  # a list of suggestions always proposes a run when it can
    return best


def _nothing(dataset: Dataset, kinds: Sequence[SuggestionKind], why_not: str) -> str:
    if "drive" in kinds:
        return "no free, reachable floor for the chair's footprint in this world"
    if why_not:
        return f"nothing to compare or rate: {why_not}"
    if not dataset.successes:
        return "nothing to compare or rate: no run reached the goal yet"
    return "nothing to compare or rate: the runs' ratings leave no doubt the map depends on"


# ---- drive -----------------------------------------------------------------------------------


def _reachable(world: World, radius: float) -> tuple[Array, Array, Any]:
    """Cell centres of the floor (``_CELL`` grid), their footprint clearance, and which lie in
    the free component that holds the world's starts."""
    xmin, xmax, ymin, ymax = world.bounds
    xs = np.arange(xmin + _CELL / 2, xmax, _CELL)
    ys = np.arange(ymin + _CELL / 2, ymax, _CELL)
    gx, gy = np.meshgrid(xs, ys)
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    fc = world.obstacle_distance(cells, radius)
    labels, _ = ndimage.label((fc > 0.02).reshape(gx.shape))
    flat = labels.ravel()
    starts = np.array([[s.x, s.y] for s in world.starts])
    idx = np.clip(
        np.floor((starts - [xmin, ymin]) / _CELL).astype(int), 0, [len(xs) - 1, len(ys) - 1]
    )
    ids = {int(flat[j * len(xs) + i]) for i, j in idx} - {0}
    return cells, fc, np.isin(flat, sorted(ids))


def _clear_line(world: World, a: Array, b: Array, radius: float) -> NDArray[np.bool_]:
    """Whether the footprint stays clear (by 0.02 m) on straight lines from each ``a (k, 2)`` to
    ``b (2,)``."""
    t = np.linspace(0.0, 1.0, 16)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    fc = world.obstacle_distance(pts.reshape(-1, 2), radius).reshape(len(a), len(t))
    return np.asarray(fc.min(axis=1) > 0.02)


def _drives(
    dataset: Dataset,
    world: World,
    result: FitResult | None,
    k: int,
    seed: int,
    measure: Measure,
    radius: float,
    why_not: str,
) -> list[Suggestion]:
    cells, cell_fc, reach = _reachable(world, radius)
    if not reach.any():
        return []
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = world.bounds
    off = rng.uniform(0.0, _STEP, 2)
    gx, gy = np.meshgrid(
        np.arange(xmin + off[0], xmax, _STEP), np.arange(ymin + off[1], ymax, _STEP)
    )
    g = np.column_stack([gx.ravel(), gy.ravel()])
    fc = world.obstacle_distance(g, radius)
    # near(g) counts obstacles, not the room's edges (unless the room is empty)
    near_fc = world.clearance(g, floor=not world.obstacles) - radius
    ci = np.clip(np.floor((g - [xmin, ymin]) / _CELL).astype(int), 0, None)
    nx = round((xmax - xmin) / _CELL)
    ny = round((ymax - ymin) / _CELL)
    ci = np.minimum(ci, [nx - 1, ny - 1])
    keep = (fc >= _TARGET_GAP) & reach[ci[:, 1] * nx + ci[:, 0]] & ~world.in_goal(g)
    g, fc, near_fc = g[keep], fc[keep], near_fc[keep]
    if not len(g):
        return []
    near = np.exp(-np.maximum(near_fc, 0.0) / _NEAR)
    covering: Callable[[Array], Array] | None = None
    if result is None:
        h = np.zeros(len(g))
        u = np.ones(len(g))
        runs = ambiguous = blame_h = np.zeros(len(g))
    else:
        h = result.model.h(g)
        coverage = uncertainty_of(result, dataset, measure="coverage")
        covering = coverage.covering
        runs = covering(g)
        chosen_u = (
            coverage if measure == "coverage" else uncertainty_of(result, dataset, measure=measure)
        )
        u = chosen_u.points(g, h=h)
        u = u / max(float(u.max()), 1e-12)
        ambiguous, blame_h = _ambiguous(result, g)
    # fresh floor (no run within sigma: e^-k, the share of bootstrap resamples in which nobody
    # went there) or floor whose h rests on few runs (u); floor many runs agree on teaches nothing
    base = near * (0.2 * np.exp(-runs) + u) / 1.2 * np.exp(-((h / 0.5) ** 2))
    # a failed run's undecided blame, until other runs have been there (the failed run is one of
    # the k): if runs that went there since left it undecided, one more will too
    blamed = near * ambiguous * np.exp(-np.maximum(runs - 1.0, 0.0))
    score = np.maximum(base, blamed)
    score = score + rng.uniform(0.0, 1e-9, len(score))  # seeded tie-break
    out: list[Suggestion] = []
    chosen: list[Array] = []
    goal, goal_r = np.asarray(world.goal.center), world.goal.radius
    # starts on free floor, away from the goal (a run that starts there ends at once)
    starts = reach & (cell_fc > 0.1) & (np.hypot(*(cells - goal).T) > goal_r + _GOAL_GAP)
    free, free_fc = cells[starts], cell_fc[starts]
    for i in np.argsort(-score, kind="stable"):
        if len(out) == k:
            break
        target = g[i]
        if any(math.dist(target, c) < _APART for c in chosen):
            continue
        start = _start_for(world, target, free, free_fc, covering, radius)
        if start is None:
            continue
        chosen.append(target)
        out.append(
            Suggestion(
                kind="drive",
                reason=_drive_reason(
                    target,
                    start,
                    float(blame_h[i] if blamed[i] > base[i] else h[i]),
                    float(u[i]),
                    float(near_fc[i]),
                    int(runs[i]),
                    blamed[i] > base[i],
                    why_not,
                ),
                score=round(float(score[i]), 6),
                start=start,
                target=Region(
                    center=(round(float(target[0]), 3), round(float(target[1]), 3)),
                    radius=TARGET_RADIUS,
                ),
            )
        )
    return out


def _ambiguous(result: FitResult, g: Array) -> tuple[Array, Array]:
    """``0.8 exp(-(h(c) / 0.25)^2)`` of the nearest failed sample ``c`` of ambiguous blame
    (``|h(c)| < 0.25``) within ``sigma`` of each point (else 0), and that ``h(c)``."""
    credit = result.credit
    pick = np.abs(credit.h) < 0.25
    out, blame = np.zeros(len(g)), np.zeros(len(g))
    if not pick.any():
        return out, blame
    d, j = cKDTree(credit.points[pick]).query(g, distance_upper_bound=result.model.sigma)
    hit = np.isfinite(d)
    blame[hit] = credit.h[pick][j[hit]]
    out[hit] = 0.8 * np.exp(-((blame[hit] / 0.25) ** 2))
    return out, blame


def _through_goal(world: World, a: Array, b: Array) -> NDArray[np.bool_]:
    """Whether straight lines from each ``a (k, 2)`` to ``b (2,)`` cross the goal disc (the run
    would end there, short of the target)."""
    c = np.asarray(world.goal.center)
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", c - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1
    )
    closest = a + t[:, None] * ab
    return np.asarray(np.hypot(*(closest - c).T) <= world.goal.radius + 0.1)


def _start_for(
    world: World,
    target: Array,
    free: Array,
    free_fc: Array,
    covering: Callable[[Array], Array] | None,
    radius: float,
) -> Pose | None:
    """A start ``_START`` from ``target`` on ``free`` floor (its footprint clearances
    ``free_fc``), facing it: a clear straight line first, then floor no run came within
    ``sigma`` of (``covering``: how many did; ``None`` before any fit), then ``_START_ROOM`` to
    spare, then about 3 m away."""
    d = np.hypot(*(free - target).T)
    ring = (d >= _START[0]) & (d <= _START[1])
    if not ring.any():
        ring = d >= 0.8
        if not ring.any():
            return None
    cand, dc, room = free[ring], d[ring], free_fc[ring]
    if len(cand) > 120:  # every k-th: enough to choose from, and cheap to score
        pick = np.arange(0, len(cand), len(cand) // 120 + 1)
        cand, dc, room = cand[pick], dc[pick], room[pick]
    line = _clear_line(world, cand, target, radius) & ~_through_goal(world, cand, target)
    # Fresh floor rather than floor driven safely (the choice before): from 1.5-3 m on driven
    # floor, paper's suggested runs needed 20 to match 20 random ones near the runs; from
    # 2.5-4 m on fresh floor with room to set off, 10 (docs/suggest.md).
    fresh = np.exp(-covering(cand)) if covering is not None else np.zeros(len(cand))
    rank = line * 4.0 + fresh * 2.0 + (room >= _START_ROOM) * 1.0 - np.abs(dc - 3.0) * 0.1
    best = cand[int(np.argmax(rank))]
    heading = math.atan2(target[1] - best[1], target[0] - best[0])
    return Pose(x=round(float(best[0]), 3), y=round(float(best[1]), 3), heading=round(heading, 4))


def _drive_reason(
    target: Array,
    start: Pose,
    h: float,
    u: float,
    fc: float,
    runs: int,
    ambiguous: bool,
    why_not: str,
) -> str:
    where = f"({target[0]:.1f}, {target[1]:.1f})"
    go = (
        f"Start at ({start.x:.1f}, {start.y:.1f}) and drive through {where}, "
        f"{fc:.2f} m from the nearest obstacle, then say how it felt."
    )
    if why_not:
        return f"Nothing is learned yet because {why_not}: passing close to something teaches the most. {go}"
    if ambiguous:
        return (
            f"A failed run passed here with its blame undecided (h = {h:.2f}): a run past it "
            f"shows whether this floor is safe for you. {go}"
        )
    if runs == 0:
        return (
            f"No run has been here yet (h = {h:.2f}, what the map assumes of floor nobody "
            f"drove): a run past it shows how close to it you are comfortable. {go}"
        )
    if u < 0.05:
        return (
            f"The map is least sure here of the floor left to learn: h = {h:.2f} rests on "
            f"{runs} run{'s' if runs > 1 else ''}. {go}"
        )
    return (
        f"The map is unsure here: h = {h:.2f} is near 0 and rests on few runs "
        f"(uncertainty {u:.2f} of the most). {go}"
    )


# ---- compare and rate ------------------------------------------------------------------------


def _run_points(result: FitResult, dataset: Dataset) -> dict[str, Array]:
    model = result.model
    return {
        d.id: model.barrier_points(d.states[:: max(1, len(d) // 20)])[
            :, model.points.learned
        ].reshape(-1, 2)
        for d in dataset.successes
    }


def _covers(
    pts: dict[str, Array], sigma: float
) -> tuple[dict[str, NDArray[np.int64]], NDArray[np.bool_]]:
    """For each run, the cells (of a ``sigma / 2`` grid) of its points, and for every run which
    cells lie within ``sigma`` of one of its points: ``(runs, ny, nx)`` (a dilation per run)."""
    every = np.vstack(list(pts.values()))
    cell = sigma / 2.0
    origin = every.min(axis=0) - sigma
    shape = (np.floor((every.max(axis=0) + sigma - origin) / cell) + 1).astype(int)
    r = int(np.ceil(sigma / cell))
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = (dx * dx + dy * dy) * cell * cell <= sigma * sigma
    cells = {i: np.floor((p - origin) / cell).astype(np.int64) for i, p in pts.items()}
    covered = np.zeros((len(pts), int(shape[1]), int(shape[0])), dtype=bool)
    for j, c in enumerate(cells.values()):
        covered[j, c[:, 1], c[:, 0]] = True
        covered[j] = ndimage.binary_dilation(covered[j], structure=disc)
    return cells, covered


def _compares(
    dataset: Dataset, result: FitResult, answered: set[frozenset[str]]
) -> list[Suggestion]:
    runs = dataset.successes
    if len(runs) < 2:
        return []
    pts = _run_points(result, dataset)
    cells, covered = _covers(pts, result.model.sigma)
    # share[a, b]: the share of run a's points within sigma of run b's
    share = np.stack([covered[:, c[:, 1], c[:, 0]].mean(axis=1) for c in cells.values()])
    overlap = (share + share.T) / 2
    rewards = np.array([d.reward for d in runs])
    span = max(float(np.ptp(rewards)), 1e-6)
    close = np.exp(-np.abs(rewards[:, None] - rewards[None, :]) / (_CLOSE * span))
    out = []
    for i, j in zip(*np.triu_indices(len(runs), 1), strict=True):
        a, b = runs[i], runs[j]
        if overlap[i, j] <= 0 or frozenset((a.id, b.id)) in answered:
            continue
        if abs(a.reward - b.reward) > _CLOSE * span:  # the ratings tell them apart already
            continue
        out.append(
            Suggestion(
                kind="compare",
                reason=(
                    f"Runs {a.id} and {b.id} passed the same floor ({100 * overlap[i, j]:.0f} % of "
                    f"their paths) and their rewards are close ({a.reward:.2f} and "
                    f"{b.reward:.2f}): which felt safer decides where h lies between them."
                ),
                score=round(float(overlap[i, j] * close[i, j]), 6),
                runs=(a.id, b.id),
                question=QUESTION,
                answers=ANSWERS,
            )
        )
    return out


def _rates(dataset: Dataset, result: FitResult) -> list[Suggestion]:
    unrated = [d for d in dataset.successes if d.rank is None]
    if not unrated:
        return []
    pts = _run_points(result, dataset)
    every = np.vstack([pts[d.id] for d in unrated])
    run = np.repeat(np.arange(len(unrated)), [len(pts[d.id]) for d in unrated])
    reward = np.array([d.reward for d in unrated])
    rests = result.model.h(every) - reward[run] < 0.05  # h on its bound: the rating moves it
    shares = np.bincount(run, weights=rests, minlength=len(unrated)) / np.bincount(run)
    return [
        Suggestion(
            kind="rate",
            reason=(
                f"Run {d.id} is not rated yet, and h rests on its reward ({d.reward:.2f}) over "
                f"{100 * share:.0f} % of its path: how safe it felt moves the map there."
            ),
            score=round(float(share), 6),
            runs=(d.id,),
        )
        for d, share in zip(unrated, shares, strict=True)
        if share > 0
    ]


def suggestions_json(
    suggestions: Sequence[Suggestion], *, world: World, seed: int, k: int, runs: int
) -> dict[str, Any]:
    """The ``casl.suggestions/v1`` document (``docs/suggest.md``)."""
    return {
        "format": SUGGESTIONS_FORMAT,
        "world": world.name,
        "seed": seed,
        "k": k,
        "runs": runs,
        "measure": SUGGEST_MEASURE,
        "suggestions": [s.model_dump(mode="json", exclude_defaults=True) for s in suggestions],
    }


__all__ = [
    "ANSWERS",
    "KINDS",
    "QUESTION",
    "SUGGESTIONS_FORMAT",
    "Region",
    "Suggestion",
    "SuggestionKind",
    "check_world",
    "suggest",
    "suggestions_json",
]
