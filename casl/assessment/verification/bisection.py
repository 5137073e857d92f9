"""The bisection of the state cells: the top grid over the floor and the headings, each cell's
status decided level by level, the undecided bisected in ``x``, ``y`` and heading down to
``min_cell`` (:func:`_bisect`)."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from casl.assessment.verification.assist import _Assist, _learned
from casl.assessment.verification.backend import square_range
from casl.assessment.verification.classify import _decide
from casl.assessment.verification.config import OUTSIDE, UNKNOWN, VerifyConfig
from casl.assessment.verification.floor import Extremes, _Floor, _maxima, _Pack
from casl.assessment.verification.grid import _split
from casl.core.kernel import Array, row_blocks
from casl.data.world import World

HEADING_SPLITS = 1  # a cell left unknown above min_cell is tried as two heading halves first
CHUNK = 2048  # cells evaluated together (bounds the working memory)


def _bisect(
    floor: _Floor, a: _Assist, cfg: VerifyConfig, world: World, pool: ThreadPoolExecutor
) -> tuple[Array, Array, NDArray[np.int8], Array]:
    """The leaves of the bisection of ``world``'s floor by ``cfg``'s grid: lower corners ``(N,
    3)``, sides ``(N, 3)``, statuses ``(N,)`` and witnesses ``(N, 3)`` (NaN but for violated
    cells). The heading sectors' bounds and each level's chunks of cells run on ``pool``."""
    pts = a.pts
    xmin, xmax, ymin, ymax = world.bounds
    s = cfg.cell
    nx, ny, nt = math.ceil((xmax - xmin) / s), math.ceil((ymax - ymin) / s), cfg.headings
    dth = 2 * np.pi / nt
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    xy = np.column_stack([xmin + s * gi.ravel(), ymin + s * gj.ravel()])
    extremes: Extremes = {}  # the floor's running extremes, shared by the top cells' sectors
    out2d = _outside_squares(floor, a, xy, s, extremes)

    leaves_lo: list[Array] = []
    leaves_level: list[tuple[int, int]] = []  # (level, how many leaves) of each part
    leaves_status: list[NDArray[np.int8]] = []
    leaves_witness: list[Array] = []
    outside = np.column_stack(
        [np.repeat(xy[out2d], nt, axis=0), np.tile(-np.pi + dth * np.arange(nt), int(out2d.sum()))]
    )
    leaves_lo.append(outside)
    leaves_status.append(np.full(len(outside), OUTSIDE, np.int8))
    leaves_level.append((0, len(outside)))
    leaves_witness.append(np.full((len(outside), 3), np.nan))
    inside = xy[~out2d]
    todo = np.column_stack(
        [np.repeat(inside, nt, axis=0), np.tile(-np.pi + dth * np.arange(nt), len(inside))]
    )
    side, width = s, dth
    base = None

    def reach_of(level: int) -> float:  # how far a cell's points lie from its centre's node
        return (floor.f + s / 2**level) / math.sqrt(2) + float(pts.ahead.max()) * dth / 2**level / 2

    # every level's sliding maxima, computed beside the heading sectors' bounds
    maxima = {
        level: pool.submit(_maxima, floor, reach_of(level)) for level in range(cfg.levels + 1)
    }
    # The squares' bounds of h over the top cells' boxes, one heading sector at a time; the
    # children's boxes lie in their parent's, so they inherit them.
    hsq = np.empty((len(todo), len(pts.ahead)))
    sectors = range(nt)
    ranges = pool.map(lambda t: square_range(floor, pts, todo[t::nt], s, dth, extremes), sectors)
    for t, bounds in zip(sectors, ranges, strict=True):
        hsq[t::nt] = bounds
    extremes.clear()  # the levels read none of them: their memory goes before the cells'
    per = 1
    for level in range(cfg.levels + 1):
        if not len(todo):
            break
        pack = _Pack(floor, reach_of(level), base, maxima.pop(level).result())
        base = pack.fields
        depth = HEADING_SPLITS if level < cfg.levels else 0
        last = level == cfg.levels
        st, witness, hsq = _decide_all(pool, pack, a, todo, side, width, depth, hsq, per, not last)
        done = st != UNKNOWN if not last else np.ones(len(todo), bool)
        leaves_lo.append(todo[done])
        leaves_status.append(st[done])
        leaves_level.append((level, int(done.sum())))
        leaves_witness.append(witness[done])
        if last:
            break
        todo = _split(todo[~done], side, width)
        hsq, per = hsq[~done], 8  # the children read their parent's
        side, width = side / 2, width / 2

    lo = np.concatenate(leaves_lo)
    sizes = np.array([[s, s, dth]]) / 2.0 ** np.arange(cfg.levels + 1)[:, None]  # by level
    levels, counts = zip(*leaves_level, strict=True)
    size = np.repeat(sizes[list(levels)], counts, axis=0)
    return lo, size, np.concatenate(leaves_status), np.concatenate(leaves_witness)


def _decide_all(
    pool: ThreadPoolExecutor,
    pack: _Pack,
    a: _Assist,
    todo: Array,
    side: float,
    width: float,
    depth: int,
    hsq: Array,
    per: int = 1,
    bounds: bool = True,
) -> tuple[NDArray[np.int8], Array, Array]:
    """:func:`_decide` on the cells ``todo`` of one level, ``CHUNK`` at a time on ``pool``'s
    threads: each chunk reads only its own rows, so the outcome is that of one thread. Each cell
    screens the candidate inputs afresh (a parent's best candidates are often not its
    children's: inherited, they left 4 points more of doorway's ``S`` unknown). ``hsq``: each
    cell's bounds of ``h``, or with ``per`` > 1 its parent's (cells ``per i`` to ``per (i + 1)``
    are the children of row ``i``: :func:`_split`'s order). Returned with the statuses and
    witnesses: each cell's narrowed bounds of ``h`` for its children, if ``bounds`` (the last
    level has none: its cells' would take 100 MB on cluttered, an empty array instead)."""
    st = np.full(len(todo), UNKNOWN, np.int8)
    witness = np.full((len(todo), 3), np.nan)
    tight = np.empty((len(todo) if bounds else 0, hsq.shape[1]))

    def decide(part: slice) -> None:  # each thread stores its own chunk's outcome
        own = hsq[part] if per == 1 else hsq[np.arange(part.start, part.stop) // per]
        st[part], witness[part], _, narrowed = _decide(
            pack, a, todo[part], side, width, None, depth, own
        )
        if bounds:
            tight[part] = narrowed

    for _ in pool.map(decide, row_blocks(len(todo), CHUNK)):
        pass  # waits for every chunk, and raises what a chunk raised
    return st, witness, tight


def _outside_squares(
    floor: _Floor, a: _Assist, xy: Array, s: float, extremes: Extremes
) -> NDArray[np.bool_]:
    """Which top squares (lower corners ``xy``, side ``s``) are outside ``S`` at every heading,
    found once for all of them where ``S`` has no heading (no learned point turns with it)."""
    learned = _learned(a.pts)
    if not np.any(learned.ahead):  # S has no heading: find the cells outside it once
        flat = np.column_stack([xy, np.full(len(xy), -np.pi)])
        hhi = square_range(floor, learned, flat, s, 2 * np.pi, extremes)
        return np.asarray((hhi < a.level).any(axis=1))
    return np.zeros(len(xy), bool)
