"""The verification's per-cell arithmetic compiled (:mod:`casl.assessment.verification._cells`:
plain C in ``_cells_core.c``, its arrays checked by the Cython module ``_cells.pyx``), when the
package was built with it. The steps, one function each (what the tests hold to numpy, step by
step): the cells' Taylor data with the range of ``h``
(:func:`casl.assessment.verification.bounds._expand`,
:func:`~casl.assessment.verification.bounds._h_range`) and the screen's coefficients
(:func:`expand`); that range narrowed by the squares' bounds (:func:`tighten`); the candidates the
screen picks (:func:`~casl.assessment.verification.bounds._screen`,
:func:`~casl.assessment.verification.bounds._best`: :func:`screen`); the verdict of the tried
inputs' row bounds (:func:`~casl.assessment.verification.bounds._row_bounds`, reduced over the
points and inputs as :func:`casl.assessment.verification.classify._band` reduces them:
:func:`bounded`); and the violation search (:func:`casl.assessment.verification.classify._violated`:
:func:`violated`). What the verification runs, :func:`classify`, is all of them on one cell at a
time (``classify._band``'s steps); and the squares' extremes over a top cell's boxes
(:func:`starts`, :func:`windows`).

Why: numpy makes a temporary array of every cell and barrier point for each of the ~150
operations of these bounds, and the (cells, inputs, points) bounds are only ever reduced to two
flags per cell; in C each (cell, point) stays in registers, and each cell's Taylor data (3.6 kB)
in the cache from its expansion to its status, where the steps one at a time wrote a chunk's
(7 MB) to memory and read it back four times. The formulas are the same, in the same order and
with no fused multiply-adds, so the two agree to rounding (``tests/test_verification_compiled.py``).
The numpy code stays the reference and the fallback of an install without a C compiler or with
``CASL_PUREPYTHON=1`` (:data:`AVAILABLE`); :mod:`casl.assessment.verification.backend` chooses
between them.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from casl.assessment.verification.assist import _Assist, _Points
from casl.assessment.verification.bounds import _Cells, _screen_inputs
from casl.assessment.verification.config import CERTIFIED, OUTSIDE, UNKNOWN, VIOLATED
from casl.assessment.verification.floor import _Floor, _Pack
from casl.core.backends import PUREPYTHON, available
from casl.core.kernel import Array

_cells: ModuleType | None = None  # CASL_PUREPYTHON=1: numpy's cells, the extension not imported
if not PUREPYTHON:
    try:
        from casl.assessment.verification import _cells
    except ImportError:  # built without a C compiler: the numpy code
        pass

AVAILABLE = _cells is not None  # whether this installation has the compiled cells
BACKENDS = available(AVAILABLE)  # what ``VerifyConfig(backend=...)`` can name here

# The fields of expand's output (_cells_core.h's order, the one place it is written): the (n, K)
# fields of _Cells by name, then h's range; none without the compiled cells.
LAYOUT: tuple[str, ...] = _cells.FIELDS if _cells is not None else ()
_RANGE = ("hlo", "hhi")
FIELDS = tuple(name for name in LAYOUT if name not in _RANGE)


def classify(
    pack: _Pack,
    a: _Assist,
    lo: Array,
    side: float,
    dth: float,
    tight: Array,
    rest: NDArray[np.int64],
    by_input: Array,
    by_cell: Array,
    best: NDArray[np.int64] | None,
    tries: int,
    most: int,
) -> tuple[NDArray[np.int8], NDArray[np.int64]]:
    """:func:`casl.assessment.verification.classify._classify` for the cells ``lo`` that the
    squares' bounds leave open (the rows ``rest`` of ``tight``, narrowed in place), each cell done
    start to end in one pass: :func:`expand`, :func:`tighten`, :func:`screen` (unless its ``best``
    candidates are given), :func:`bounded` and :func:`violated`, the same compiled functions on one
    cell's data at a time, which stays in the cache. The rows needing no bound: ``by_input (K, U)``,
    ``by_cell (n, K)`` (:func:`casl.assessment.verification.bounds._penalties`). Each cell's status
    (``casl.assessment.verification.config``'s) and its ``tries`` candidates ``(n, tries)`` (zeros
    where it left the band before the screen)."""
    assert _cells is not None
    assert tight.flags.c_contiguous and tight.dtype == np.float64
    p = a.pts
    gains = a.gains
    mode = 0 if len(gains) == 1 else 1 if gains[1] < gains[0] else 2
    v, omega, spread, lift = _screen_inputs(a, by_input)
    screened = best is None
    best = np.zeros((len(lo), tries), np.int64) if best is None else np.array(best, np.int64)
    code = np.empty(len(lo), np.uint8)
    _cells.classify(
        **_cells_on_floor(pack, a, lo, side, dth),
        learned=np.ascontiguousarray(p.learned, dtype=np.uint8),
        rear=np.ascontiguousarray(p.rear, dtype=np.uint8),
        tail=a.tail,
        level=a.level,
        alpha=gains[0],
        recovery=gains[-1],
        mode=mode,
        tight=tight,
        rest=np.ascontiguousarray(rest, dtype=np.int64),
        candidates=np.ascontiguousarray(a.candidates, dtype=float),
        u_min=np.ascontiguousarray(a.u_min, dtype=float),
        u_max=np.ascontiguousarray(a.u_max, dtype=float),
        v=v,
        omega=omega,
        spread=np.ascontiguousarray(spread),
        by_input=lift,
        by_cell=np.ascontiguousarray(by_cell, dtype=np.float32),
        best=best,
        screen=screened,
        most=most,
        status=code,
    )
    return _STATUS_OF_CODE[code], best


# _cells.classify's status codes (_cells_core.h's) as casl.assessment.verification.config's, by name
_STATUS_OF_CODE = np.zeros(4, np.int8)
if _cells is not None:
    for _code, _status in (
        (_cells.CERTIFIED, CERTIFIED),
        (_cells.VIOLATED, VIOLATED),
        (_cells.UNKNOWN, UNKNOWN),
        (_cells.OUTSIDE, OUTSIDE),
    ):
        _STATUS_OF_CODE[_code] = _status


def starts(
    floor: _Floor,
    pts: _Points,
    lo: Array,
    side: float,
    cos: tuple[Array, Array],
    sin: tuple[Array, Array],
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """:func:`casl.assessment.verification.floor._square_range`'s windows for the cells ``lo (n,
    3)`` of one heading sector (``cos``, ``sin``: the range of each cell's heading's cosine and
    sine, ``(n,)`` each): the first floor square of each point's box ``(n, K)`` in ``x`` and in
    ``y``, and per point the most squares a cell's box spans ``(K,)``, in ``x`` and in ``y``."""
    assert _cells is not None
    n, k = len(lo), len(pts.ahead)
    a0, b0 = np.empty((n, k), np.int64), np.empty((n, k), np.int64)
    wa, wb = np.empty(k, np.int64), np.empty(k, np.int64)
    rows, cols = floor.shape
    cmin, cmax, smin, smax = (np.ascontiguousarray(c, dtype=float) for c in (*cos, *sin))
    _cells.starts(
        np.ascontiguousarray(lo, dtype=float),
        cmin,
        cmax,
        smin,
        smax,
        side,
        np.ascontiguousarray(pts.ahead, dtype=float),
        np.ascontiguousarray(pts.rims, dtype=float),
        floor.x0,
        floor.y0,
        floor.f,
        rows,
        cols,
        a0,
        b0,
        wa,
        wb,
    )
    return a0, b0, wa, wb


def windows(
    floor: _Floor,
    a0: NDArray[np.int64],
    b0: NDArray[np.int64],
    wa: NDArray[np.int64],
    wb: NDArray[np.int64],
    learned: NDArray[np.bool_],
) -> Array:
    """:func:`casl.assessment.verification.floor._square_range`'s reading of the floor: over the
    squares ``[a0, a0 + wa) x [b0, b0 + wb)`` of each cell and point (``(n, K)`` starts, ``(K,)``
    widths), the largest ``floor.hhi`` at a learned point, else the least ``floor.hlo``, ``(n,
    K)``; the same values as the running extremes of the whole floor read there, without
    computing them."""
    assert _cells is not None
    out = np.empty(a0.shape)
    _cells.windows(
        np.ascontiguousarray(floor.hlo, dtype=float),
        np.ascontiguousarray(floor.hhi, dtype=float),
        np.ascontiguousarray(a0, dtype=np.int64),
        np.ascontiguousarray(b0, dtype=np.int64),
        np.ascontiguousarray(wa, dtype=np.int64),
        np.ascontiguousarray(wb, dtype=np.int64),
        np.ascontiguousarray(learned, dtype=np.uint8),
        out,
    )
    return out


class _OnFloor(TypedDict):
    """The keyword arguments :func:`_cells_on_floor` gives (typed, so that mypy checks each
    call)."""

    fields: Array
    cols: int
    x0: float
    y0: float
    f: float
    lo: Array
    cos: Array
    sin: Array
    side: float
    dth: float
    ahead: Array
    rims: Array


def _cells_on_floor(pack: _Pack, a: _Assist, lo: Array, side: float, dth: float) -> _OnFloor:
    """The arguments :func:`expand` and :func:`classify` begin with: the floor pack (its fields,
    columns, origin and step), the cells (lower corners, their middle heading's cosine and sine,
    sides) and the barrier points (look-ahead, rims). numpy's cosines, as ``_expand``'s (its SIMD
    sine may differ from libm's in the last bit)."""
    floor, p = pack.floor, a.pts
    lo = np.ascontiguousarray(lo, dtype=float)
    theta = lo[:, 2] + dth / 2
    return _OnFloor(
        fields=pack.fields,
        cols=floor.shape[1],
        x0=floor.x0,
        y0=floor.y0,
        f=floor.f,
        lo=lo,
        cos=np.cos(theta),
        sin=np.sin(theta),
        side=side,
        dth=dth,
        ahead=np.ascontiguousarray(p.ahead, dtype=float),
        rims=np.ascontiguousarray(p.rims, dtype=float),
    )


def expand(
    pack: _Pack, a: _Assist, lo: Array, side: float, dth: float
) -> tuple[_Cells, Array, Array, Array, NDArray[np.float32]]:
    """``_expand(pack, a, lo, side, dth)``, and ``_h_range`` of it (low, high), in one compiled
    pass; the array the cells' fields view, ``(len(LAYOUT), n, K)``, for :func:`bounded`;
    and the screen's terms ``(n, K, 4)``
    (:func:`casl.assessment.verification.bounds._screen_terms`)."""
    assert _cells is not None
    p = a.pts
    n, k = len(lo), len(p.ahead)
    out = np.empty((len(LAYOUT), n, k))
    terms = np.empty((n, k, 4), np.float32)
    gains = a.gains
    _cells.expand(
        **_cells_on_floor(pack, a, lo, side, dth),
        tail=a.tail,
        out=out,
        level=a.level,
        alpha=gains[0],
        below=gains[-1],
        terms=terms,
    )
    cells = _Cells(
        theta=lo[:, 2] + dth / 2,
        **{name: out[LAYOUT.index(name)] for name in FIELDS},
        rho=side / math.sqrt(2) + p.ahead * dth / 2,
        r_xy=side / math.sqrt(2),
        r_th=dth / 2,
        half=side / 2,
    )
    hlo, hhi = (out[LAYOUT.index(name)] for name in _RANGE)
    return cells, hlo, hhi, out, terms


def tighten(
    data: Array, tight: Array, rest: NDArray[np.int64], a: _Assist
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """:func:`expand`'s range of ``h`` (in ``data``, in place) narrowed by the rows ``rest`` of
    ``tight`` (the squares' or a parent's bounds, ``(N, K)``, which take the narrowed bounds),
    as :func:`casl.assessment.verification.classify._classify` narrows them; and which cells are
    outside ``S`` and which ones stopping serves."""
    assert _cells is not None
    assert tight.flags.c_contiguous and tight.dtype == np.float64
    verdict = np.zeros(len(rest), np.uint8)
    _cells.tighten(
        data,
        tight,
        np.ascontiguousarray(rest, dtype=np.int64),
        np.ascontiguousarray(a.pts.learned, dtype=np.uint8),
        a.level,
        verdict,
    )
    return verdict == 1, verdict == 2


def screen(
    terms: NDArray[np.float32],
    rows: NDArray[np.int64],
    a: _Assist,
    by_input: Array,
    by_cell: Array,
    m: int,
) -> NDArray[np.int64]:
    """``_best(_screen(...), m)`` of the cells ``rows`` of :func:`expand`'s ``terms`` (the band),
    with the rows needing no bound ``by_input (K, U)`` and ``by_cell (nb, K)``
    (:func:`casl.assessment.verification.bounds._penalties`): each cell's ``m`` best candidates
    ``(nb, m)``, indices into ``a.candidates``."""
    assert _cells is not None
    v, omega, spread, lift = _screen_inputs(a, by_input)
    best = np.empty((len(rows), m), np.int64)
    _cells.screen(
        terms,
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(by_cell, dtype=np.float32),
        v,
        omega,
        np.ascontiguousarray(spread),
        lift,
        best,
    )
    return best


def bounded(
    data: Array,
    rows: NDArray[np.int64],
    a: _Assist,
    tries: NDArray[np.int64],
    hlo: Array,
    by_input: Array,
    by_cell: Array,
    side: float,
    dth: float,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """For the cells ``rows`` of :func:`expand`'s ``data`` (the band; sides ``side``, ``dth``),
    with their ``tries (nb, m)`` indices into ``a.candidates``, ``h``'s lower bounds ``hlo (nb,
    K)`` and the rows needing no bound (``by_input (K, U)``, ``by_cell (nb, K)``,
    :func:`casl.assessment.verification.bounds._penalties`):
    whether some tried input's row bounds are ``>= 0`` at every point (the cell is certified),
    and whether some tried input's rows are at the centre state (no violation is sought there)."""
    assert _cells is not None
    gains = a.gains
    mode = 0 if len(gains) == 1 else 1 if gains[1] < gains[0] else 2
    recovery = gains[-1]
    nb = len(rows)
    ok = np.zeros(nb, np.uint8)
    near = np.zeros(nb, np.uint8)
    _cells.bounded(
        data,
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(hlo, dtype=float),
        np.ascontiguousarray(tries, dtype=np.int64),
        np.ascontiguousarray(a.candidates, dtype=float),
        np.ascontiguousarray(by_input, dtype=np.float32),
        np.ascontiguousarray(by_cell, dtype=np.float32),
        np.ascontiguousarray(a.pts.ahead, dtype=float),
        a.level,
        gains[0],
        recovery,
        mode,
        side,
        dth,
        ok,
        near,
    )
    return ok.view(bool), near.view(bool)


def violated(
    data: Array, rows: NDArray[np.int64], c: _Cells, a: _Assist, most: int
) -> NDArray[np.bool_]:
    """``_violated`` at the cells ``rows`` of :func:`expand`'s ``data`` and cells ``c``: whether
    each centre state is provably in ``S`` with no bounded input meeting the filter's rows (of
    which the ``most`` tightest, at most 8)."""
    assert _cells is not None
    p = a.pts
    theta = c.theta[rows]
    gains = a.gains
    out = np.zeros(len(rows), np.uint8)
    _cells.violated(
        data,
        np.ascontiguousarray(rows, dtype=np.int64),
        np.cos(theta),  # numpy's, as _violated's
        np.sin(theta),
        np.ascontiguousarray(p.ahead, dtype=float),
        np.ascontiguousarray(p.rims, dtype=float),
        np.ascontiguousarray(p.learned, dtype=np.uint8),
        np.ascontiguousarray(p.rear, dtype=np.uint8),
        np.ascontiguousarray(a.u_min, dtype=float),
        np.ascontiguousarray(a.u_max, dtype=float),
        np.ascontiguousarray(a.candidates, dtype=float),
        a.level,
        gains[0],
        gains[-1],
        most,
        out,
    )
    return out.view(bool)


def feasible_rows(
    c: Array, d: Array, used: NDArray[np.bool_], u_min: Array, u_max: Array
) -> NDArray[np.bool_]:
    """:func:`casl.assessment.verification.rows.feasible_rows` as the compiled violation search
    computes it (at most 8 rows per state): what the tests hold it to."""
    assert _cells is not None
    out = np.zeros(len(d), np.uint8)
    _cells.feasible_rows(
        np.ascontiguousarray(c, dtype=float),
        np.ascontiguousarray(d, dtype=float),
        np.ascontiguousarray(used, dtype=np.uint8),
        np.ascontiguousarray(u_min, dtype=float),
        np.ascontiguousarray(u_max, dtype=float),
        out,
    )
    return out.view(bool)
