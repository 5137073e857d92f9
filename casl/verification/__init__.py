"""Verify the learned safety: where the assist can keep its promise, and where ``h`` says safe but
the chair would touch something.

The assist is ``casl.SafetyFilter(model)``: with ``p_k(x)`` the barrier points of the state ``x =
(x, y, heading)``, ``w_k(x, u) = pdot_k`` their velocities and ``S = {x : h(p_k(x)) >= level`` at
every *learned* point ``k}`` (the chair's footprint in the learned safe set), it asks for an input
of the box ``u_min <= u <= u_max`` meeting every row of :meth:`casl.SafetyFilter.barrier_condition`

    g_k(x, u) = grad h(p_k) . w_k(x, u) + alpha (h(p_k) - level) >= 0,

the rim carried ahead always, a rim point of the footprint only while it lies behind the heading and
reversing would lower ``h`` there (``casl.filter``). :func:`verify` covers the world's floor by a
grid of cells ``cell x cell`` over ``(x, y)`` and ``headings`` cells over the heading, and gives
each cell a status:

* ``outside``: no state of the cell is in ``S`` (an upper bound of ``h`` at some learned point,
  over the whole cell, is below ``level``);
* ``certified``: every state of the cell that lies in ``S`` admits a bounded input meeting every
  row. Proved for one input ``u`` of a small candidate set over the whole cell (or over each of
  its two heading halves), with a bound, never a sample. The row is expanded about the cell's
  centre state ``x0`` from the floor node nearest each point ``p_k(x0)`` (:func:`_expand`):
  its value and state gradient there are linear in ``u``, and its state second derivative over
  the cell is bounded through ``M >= ||Hess h||``, ``T >= ||D^3 h||`` and ``G >= |grad h|`` over
  the points' box (:func:`_row_bounds`):

      g_k >= g_k(x0) - |d g_k / dx| s / 2 - |d g_k / dy| s / 2 - |d g_k / dheading| dth / 2
             - ((T |Du| + alpha M) rho^2 + 2 M |Du| r_xy r_th + (3 M l |Du| + G |Du| + alpha
             G l) r_th^2) / 2

  (``Du = (v, l omega)``, ``l`` the point's look-ahead, ``r_xy`` half the cell's diagonal,
  ``r_th = dth / 2``, ``rho = r_xy + l r_th``; the node's Taylor errors added), second order
  in the cell's size; or of first order, ``grad h(p0) . w(theta0) - (M rho + |grad h| r_th) |Du|
  + alpha (min h - level)``; the larger. The candidates bounded are the three best by a screen
  at the top level, inherited by the children (the choice is a guess; the proof is not). Rows of
  learned points need no bound for ``u = 0`` or, on the footprint's rim, for ``v >= 0``: on
  ``S`` their ``h >= level``, and the filter keeps such a row only where ``grad h . heading >
  0``. So a cell whose rim carried ahead has ``min h >= level`` is certified by ``u = 0`` (the
  chair can stop);
* ``violated``: at the cell's centre, in ``S``, no bounded input meets the rows: the rows from
  the nodes' Taylor data, each relaxed by its error bound (a rear row whose use is in doubt
  dropped), are still infeasible by an exact two-input test (some vertex of the polygon ``box &
  {C u >= d}`` meets them all, :func:`feasible_rows`); ``witness`` gives the state. Such a cell
  is not bisected further;
* ``unknown``: neither, down to ``min_cell`` (cells are bisected in ``x``, ``y`` and heading).

**The floor bounds** are in :mod:`casl.verification.floor`.

**False-safe**: a cell is flagged when some state of it might have ``h >= level`` at every learned
point (it is not ``outside``) while the footprint (the disc of the chair's ``radius``) overlaps an
obstacle or leaves the floor (``World.clearance`` minus the cell's half-diagonal is below the
radius: the clearance is 1-Lipschitz). Flags are refined by bisection to ``min_cell`` too; a flag
may be a false alarm, never a miss. The false-safe area is the floor area of the flagged cells.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from casl.dynamics import Unicycle
from casl.errors import InvalidConfig
from casl.filter import FilterConfig, SafetyFilter
from casl.kernel import Array, rbf_features
from casl.model import SafetyModel
from casl.verification.assist import _Assist as _Assist
from casl.verification.assist import _candidates as _candidates
from casl.verification.assist import _learned as _learned
from casl.verification.assist import _Points as _Points
from casl.verification.assist import _tail as _tail
from casl.verification.config import CERTIFIED as CERTIFIED
from casl.verification.config import OUTSIDE as OUTSIDE
from casl.verification.config import STATUSES as STATUSES
from casl.verification.config import UNKNOWN as UNKNOWN
from casl.verification.config import VERIFICATION_FORMAT as VERIFICATION_FORMAT
from casl.verification.config import VIOLATED as VIOLATED
from casl.verification.config import Status as Status
from casl.verification.config import VerifyConfig as VerifyConfig
from casl.verification.floor import _GX as _GX
from casl.verification.floor import _GY as _GY
from casl.verification.floor import _H as _H
from casl.verification.floor import _HESS as _HESS
from casl.verification.floor import _HXX as _HXX
from casl.verification.floor import _HXY as _HXY
from casl.verification.floor import _HYY as _HYY
from casl.verification.floor import _M as _M
from casl.verification.floor import _T as _T
from casl.verification.floor import _TERMS as _TERMS
from casl.verification.floor import _THIRD as _THIRD
from casl.verification.floor import FAR as FAR
from casl.verification.floor import FOURTH as FOURTH
from casl.verification.floor import NEAR as NEAR
from casl.verification.floor import TILE as TILE
from casl.verification.floor import _factors as _factors
from casl.verification.floor import _Floor as _Floor
from casl.verification.floor import _Pack as _Pack
from casl.verification.floor import _running as _running
from casl.verification.floor import _square_range as _square_range
from casl.verification.floor import _tail_of as _tail_of
from casl.verification.grid import _angle_range as _angle_range
from casl.verification.grid import _split as _split
from casl.verification.margins import Margins as Margins
from casl.verification.margins import Worst as Worst
from casl.verification.margins import margins as margins
from casl.verification.result import Region as Region
from casl.verification.result import Verification as Verification
from casl.world import World

TRIES = 3  # candidates per cell whose bounds are computed (the best by the screen)
HEADING_SPLITS = 1  # a cell left unknown above min_cell is tried as two heading halves first
VIOLATION_ROWS = 8  # the tightest rows a violation is looked for with (fewer: a relaxation)
CHUNK = 2048  # cells evaluated together (bounds the working memory)
BYTES_PER_CELL = 2000  # >= the peak working memory per top-level cell (measured 500-900 bytes)
EVIDENCE_TOLERANCE = (
    0.1  # [m] a contact this far (plus the look-ahead) from every surface: another world
)


# ---- the state cells ---------------------------------------------------------------------------


@dataclass
class _Cells:
    """Per cell ``(n,)`` and point ``(n, K)``, the Taylor data of :func:`_expand`."""

    theta: Array  # (n,) the cells' middle headings
    hc: Array  # (n, K) h at the point of the cell's centre state (from the node's Taylor)
    ge: Array  # grad h there . heading
    gp: Array  # grad h there . left
    gx: Array
    gy: Array
    hep: Array  # Hess h (heading, left), (left, left)
    hpp: Array
    hex_: Array  # (Hess h . heading) x, y; (Hess h . left) x, y
    hey: Array
    hpx: Array
    hpy: Array
    eh: Array  # >= |h - hc| at that point
    eg: Array  # >= |grad h - (gx, gy)| there
    eH: Array  # >= ||Hess h - the Hessian used|| there
    m: Array  # >= ||Hess h|| over the points' box
    t: Array  # >= ||D^3 h|| over it
    g: Array  # >= |grad h| over it
    rho: Array  # (K,) >= |p - p(centre)| over the cell: r_xy + l r_theta
    r_xy: float  # half the cell's diagonal
    r_th: float  # half its heading width
    half: float  # half its side


def _at_nodes(
    pack: _Pack, a: _Assist, lo: Array, side: float, dth: float, fields: int
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """For the centre state of each cell (lower corners ``lo (n, 3)``, sides ``side`` and
    ``dth``): its heading, ``cos`` and ``sin`` ``(n, 1)``, each barrier point's offset ``(dx,
    dy)`` from its nearest floor node ``(n, K)``, and the first ``fields`` rows of that node's
    Taylor data ``(fields, n, K)``."""
    floor, p = pack.floor, a.pts
    theta = lo[:, 2] + dth / 2
    cos, sin = np.cos(theta)[:, None], np.sin(theta)[:, None]
    px = lo[:, :1] + side / 2 + p.ahead * cos + p.rims[:, 0]
    py = lo[:, 1:2] + side / 2 + p.ahead * sin + p.rims[:, 1]
    ia = np.floor((px - floor.x0) / floor.f + 0.5).astype(np.int64)
    ib = np.floor((py - floor.y0) / floor.f + 0.5).astype(np.int64)
    dx = px - (floor.x0 + floor.f * ia)
    dy = py - (floor.y0 + floor.f * ib)
    r = np.take(pack.fields[:fields], ia * floor.shape[1] + ib, axis=1)
    return theta, cos, sin, dx, dy, r


def _expand(pack: _Pack, a: _Assist, lo: Array, side: float, dth: float) -> _Cells:
    """Taylor data of ``h`` at each barrier point of the centre state of each cell (lower
    corners ``lo (n, 3)``, sides ``side`` and ``dth``): from the nearest floor node ``n``, at
    ``d = p - n`` (``|d|_inf <= f / 2``, inside the node's square, whose ``T_n`` bounds the third
    derivative): ``h(p) = h_n + g_n . d + d H_n d / 2 +- T_n |d|^3 / 6``, ``grad h(p) = g_n + H_n
    d +- T_n |d|^2 / 2``, ``Hess h(p) = H_n +- T_n |d|``."""
    p = a.pts
    theta, cos, sin, dx, dy, r = _at_nodes(pack, a, lo, side, dth, len(pack.fields))  # (10, n, K)
    hxx, hxy, hyy = r[_HXX], r[_HXY], r[_HYY]
    gx = r[_GX] + hxx * dx + hxy * dy
    gy = r[_GY] + hxy * dx + hyy * dy
    hc = r[_H] + (r[_GX] + gx) * (dx / 2) + (r[_GY] + gy) * (dy / 2)
    d2 = dx * dx + dy * dy
    third = r[_THIRD]
    hex_, hey = hxx * cos + hxy * sin, hxy * cos + hyy * sin
    hpx, hpy = hxy * cos - hxx * sin, hyy * cos - hxy * sin
    eg = third * d2 / 2 + a.tail
    m = r[_M]
    rho = side / math.sqrt(2) + p.ahead * dth / 2
    return _Cells(
        theta=theta,
        hc=hc,
        ge=gx * cos + gy * sin,
        gp=gy * cos - gx * sin,
        gx=gx,
        gy=gy,
        hep=hpx * cos + hpy * sin,
        hpp=hpy * cos - hpx * sin,
        hex_=hex_,
        hey=hey,
        hpx=hpx,
        hpy=hpy,
        eh=third * d2 * np.sqrt(d2) / 6 + a.tail,
        eg=eg,
        eH=third * np.sqrt(d2) + a.tail,
        m=m,
        t=r[_T],
        g=np.hypot(gx, gy) + eg + m * rho,
        rho=rho,
        r_xy=side / math.sqrt(2),
        r_th=dth / 2,
        half=side / 2,
    )


def _h_bounds(pack: _Pack, a: _Assist, lo: Array, side: float, dth: float) -> tuple[Array, Array]:
    """:func:`_h_range` of :func:`_expand`'s cells, computing only what it needs (the test of
    every cell for ``outside`` and stopping)."""
    p = a.pts
    _, cos, sin, dx, dy, r = _at_nodes(pack, a, lo, side, dth, _M + 1)  # (9, n, K)
    gx = r[_GX] + r[_HXX] * dx + r[_HXY] * dy
    gy = r[_GY] + r[_HXY] * dx + r[_HYY] * dy
    hc = r[_H] + (r[_GX] + gx) * (dx / 2) + (r[_GY] + gy) * (dy / 2)
    d2 = dx * dx + dy * dy
    eg = r[_THIRD] * d2 / 2 + a.tail
    eh = r[_THIRD] * d2 * np.sqrt(d2) / 6 + a.tail
    ell = p.ahead
    rho = side / math.sqrt(2) + ell * dth / 2
    g = np.hypot(gx, gy) + eg + r[_M] * rho
    r_th, half = dth / 2, side / 2
    spread = (
        eh
        + (np.abs(gx) + np.abs(gy) + 2 * eg) * half
        + ell * (np.abs(gy * cos - gx * sin) + eg) * r_th
        + (r[_M] * rho**2 + g * ell * r_th**2) / 2
    )
    return hc - spread, hc + spread


def _h_range(c: _Cells, a: _Assist) -> tuple[Array, Array]:
    """Lower and upper bounds ``(n, K)`` of ``h`` at each barrier point over each cell: ``h(p(x))``
    has state gradient ``(grad h, l grad h . left)`` and a second derivative along the cell of at
    most ``M rho^2 + G l r_theta^2``."""
    ell = a.pts.ahead
    spread = (
        c.eh
        + (np.abs(c.gx) + np.abs(c.gy) + 2 * c.eg) * c.half
        + ell * (np.abs(c.gp) + c.eg) * c.r_th
        + (c.m * c.rho**2 + c.g * ell * c.r_th**2) / 2
    )
    return c.hc - spread, c.hc + spread


def _row_bounds(c: _Cells, a: _Assist, u: Array, hlo: Array) -> tuple[Array, Array]:
    """A lower bound ``(n, K, m)`` of each row ``g_k(x, u) = grad h(p_k) . w_k + alpha (h(p_k) -
    level)`` over each cell, for each cell's inputs ``u (n, m, 2)``, and the rows' values at the
    centre state (without the node's Taylor errors: a guess). Second order in the cell's
    size: the row's value and state gradient at the centre are linear in ``u`` (exact but for
    the node's Taylor errors), its state second derivative along the cell is at most

        (T |Du| + alpha M) rho^2 + 2 M |Du| r_xy r_theta + (3 M l |Du| + G |Du| + alpha G l)
        r_theta^2

    (``Du = (v, l omega)``, ``rho = r_xy + l r_theta``; ``T``, ``M``, ``G`` bound ``||D^3 h||``,
    ``||Hess h||`` and ``|grad h|`` over the points' box), and a row over a box is at least its
    centre value less the gradient's reach and half that curvature. Or, of first order,
    ``grad h(p0) . w(theta0) - (M rho + |grad h(p0)| r_theta) |Du| + alpha (min h - level)``
    with ``hlo (n, K)`` bounding ``h`` below over the points' boxes: the larger of the two."""
    al, ell = a.alpha, a.pts.ahead  # (K,)
    v, om = u[..., 0], u[..., 1]  # (n, m)
    du = np.hypot(v[:, None, :], ell[None, :, None] * om[:, None, :])  # (n, K, m)
    # Affine in (v, omega): the value, d/dx, d/dy, d/dheading of the row at the centre.
    v, om = v[:, None, :], om[:, None, :]

    def affine(cv: Array, co: Array, c1: Array) -> Array:
        return np.asarray(cv[..., None] * v + co[..., None] * om + c1[..., None])

    value = affine(c.ge, ell * c.gp, al * (c.hc - a.level))
    ddx = affine(c.hex_, ell * c.hpx, al * c.gx)
    ddy = affine(c.hey, ell * c.hpy, al * c.gy)
    ddt = affine(ell * c.hep + c.gp, ell * ell * c.hpp - ell * c.ge, al * ell * c.gp)
    # Errors of the node's Taylor data, and the curvature, each E0 + E1 |Du|.
    e1 = (
        c.eg
        + 2 * c.half * c.eH
        + (ell * c.eH + c.eg) * c.r_th
        + (c.t * c.rho**2 + 2 * c.m * c.r_xy * c.r_th + (3 * c.m * ell + c.g) * c.r_th**2) / 2
    )
    e0 = al * (
        c.eh
        + 2 * c.half * c.eg
        + ell * c.eg * c.r_th
        + (c.m * c.rho**2 + c.g * ell * c.r_th**2) / 2
    )
    bound = (
        value
        - c.half * (np.abs(ddx) + np.abs(ddy))
        - c.r_th * np.abs(ddt)
        - e1[..., None] * du
        - e0[..., None]
    )
    slope = c.eg + c.m * c.rho + (np.hypot(c.gx, c.gy) + c.eg) * c.r_th
    first = value + (al * (hlo - c.hc))[..., None] - slope[..., None] * du
    return np.maximum(bound, first), value


def _screen(c: _Cells, a: _Assist) -> Array:
    """Each candidate's rows at the centre state less their curvature, ``(n, K, U)`` in single
    precision: which candidates to bound (:func:`_row_bounds`). A guess, not a bound."""
    u = a.candidates.astype(np.float32)
    ell = a.pts.ahead.astype(np.float32)
    value = (
        c.ge.astype(np.float32)[..., None] * u[:, 0]
        + (ell * c.gp).astype(np.float32)[..., None] * u[:, 1]
        + (a.alpha * (c.hc - a.level)).astype(np.float32)[..., None]
    )
    du = np.hypot(u[:, 0], ell[:, None] * u[:, 1])  # (K, U)
    spread = (c.t * c.rho**2 + 2 * c.m * c.r_xy * c.r_th + c.g * c.r_th**2).astype(np.float32)
    return np.asarray(value - spread[..., None] * du / 2)


def _penalties(a: _Assist, lo: Array, dth: float) -> tuple[Array, Array]:
    """Rows that need no bound, as ``inf`` to add to them (0 elsewhere): ``(K, U)`` by candidate,
    a learned point's row for ``u = 0`` or, on the footprint's rim, for ``v >= 0`` (on ``S`` its
    ``h >= level``, and the filter keeps a rim row only where ``grad h . heading > 0``); ``(n,
    K)`` by cell, a rear point's row while its rim stays ahead of the heading over the whole
    cell (never a row)."""
    p, u = a.pts, a.candidates
    stops = (u[:, 0] == 0) & (u[:, 1] == 0)
    rim_row = (p.ahead == 0) & p.rear
    exempt = p.learned[:, None] & (stops[None, :] | (rim_row[:, None] & (u[:, 0] >= 0)[None, :]))
    rim_angle = np.arctan2(p.rims[:, 1], p.rims[:, 0])
    lowest, _ = _angle_range(lo[:, 2:3], lo[:, 2:3] + dth, rim_angle)  # type: ignore[arg-type]
    never = rim_row & (lowest >= 0)
    inf = np.float32(np.inf)
    return np.where(exempt, inf, np.float32(0)), np.where(never, inf, np.float32(0))


def _decide(
    pack: _Pack,
    a: _Assist,
    lo: Array,
    side: float,
    dth: float,
    best: NDArray[np.int64] | None,
    depth: int,
    hsq: Array | None,
) -> tuple[NDArray[np.int8], Array, NDArray[np.int64], Array]:
    """:func:`_classify`, and a cell it leaves unknown split in two over the heading, ``depth``
    times over: a cell whose parts are each certified or outside is certified (every state of it
    in ``S`` admits an input, not necessarily the same one), outside if all are; violated if one
    is (with its witness)."""
    status, witness, best, tight = _classify(pack, a, lo, side, dth, best, hsq)
    open_ = np.flatnonzero(status == UNKNOWN)
    if depth == 0 or not len(open_):
        return status, witness, best, tight
    n = len(open_)
    halves = np.concatenate([lo[open_], lo[open_] + np.array([0.0, 0.0, dth / 2])])
    twice = np.concatenate([tight[open_]] * 2)
    hs, hw, _, _ = _decide(
        pack, a, halves, side, dth / 2, np.concatenate([best[open_]] * 2), depth - 1, twice
    )
    first, second = hs[:n], hs[n:]
    settled = (first == CERTIFIED) | (first == OUTSIDE)
    settled &= (second == CERTIFIED) | (second == OUTSIDE)
    st = np.where(settled, CERTIFIED, UNKNOWN).astype(np.int8)
    st[(first == OUTSIDE) & (second == OUTSIDE)] = OUTSIDE
    wit = np.where((first == VIOLATED)[:, None], hw[:n], hw[n:])
    bad = (first == VIOLATED) | (second == VIOLATED)
    st[bad] = VIOLATED
    status[open_] = st
    witness[open_[bad]] = wit[bad]
    return status, witness, best, tight


def _classify(
    pack: _Pack,
    a: _Assist,
    lo: Array,
    side: float,
    dth: float,
    best: NDArray[np.int64] | None = None,
    hsq: Array | None = None,
) -> tuple[NDArray[np.int8], Array, NDArray[np.int64], Array]:
    """``outside``, ``certified``, ``violated`` or ``unknown`` for each cell (module docstring),
    the witness of each violated one (its centre state; NaN for the others) and the candidates
    bounded, ``(n, TRIES)`` indices into ``a.candidates``: ``best``'s (a parent's), or without
    it the best by :func:`_screen`; and the tightest bounds of ``h`` over the points' boxes
    (:func:`_square_range`'s kind, ``(n, K)``), of ``hsq`` (a parent's, or the squares') and
    the cell's own."""
    p = a.pts
    status = np.full(len(lo), UNKNOWN, np.int8)
    witness = np.full((len(lo), 3), np.nan)
    if best is None:
        best = np.zeros((len(lo), TRIES), np.int64)
        screen = True
    else:
        screen = False
    tight = np.where(p.learned, np.inf, -np.inf) * np.ones((len(lo), 1)) if hsq is None else hsq
    # The squares' bounds first (no expansion), then the cells' own for the rest.
    status[(tight[:, p.learned] < a.level).any(axis=1)] = OUTSIDE
    status[(status == UNKNOWN) & (tight[:, ~p.learned] >= a.level).all(axis=1)] = CERTIFIED
    rest = np.flatnonzero(status == UNKNOWN)
    if not len(rest):
        return status, witness, best, tight
    hlo, hhi = _h_bounds(pack, a, lo[rest], side, dth)
    hhi = np.where(p.learned, np.minimum(hhi, tight[rest]), hhi)
    hlo = np.where(p.learned, hlo, np.maximum(hlo, tight[rest]))
    tight = tight.copy()
    tight[rest] = np.where(p.learned, hhi, hlo)
    outside = (hhi[:, p.learned] < a.level).any(axis=1)
    stop = ~outside & (hlo[:, ~p.learned] >= a.level).all(axis=1)
    status[rest[outside]] = OUTSIDE
    status[rest[stop]] = CERTIFIED
    keep = ~outside & ~stop
    band, hlo = rest[keep], hlo[keep]
    if not len(band):
        return status, witness, best, tight
    sub = _expand(pack, a, lo[band], side, dth)
    by_input, by_cell = _penalties(a, lo[band], dth)  # (K, U), (n, K)
    if screen:
        guess = _screen(sub, a)
        guess += by_input
        guess += by_cell[..., None]
        best[band] = np.argpartition(-guess.min(axis=1), TRIES - 1, axis=1)[:, :TRIES]
    tries = best[band]
    bound, value = _row_bounds(sub, a, a.candidates[tries], hlo)  # (n, K, m)
    free = by_input.T[tries].transpose(0, 2, 1) + by_cell[..., None]
    ok = ((bound + free).min(axis=1) >= 0).any(axis=1)
    status[band[ok]] = CERTIFIED
    # Look for a violation at the centres of the others where no tried input meets the rows.
    others = np.flatnonzero(~ok & ~((value + free).min(axis=1) >= 0).any(axis=1))
    if len(others):
        cells = band[others]
        bad = _violated(_take(sub, others), a)
        status[cells[bad]] = VIOLATED
        witness[cells[bad]] = lo[cells[bad]] + np.array([side / 2, side / 2, dth / 2])
    return status, witness, best, tight


def _take(c: _Cells, rows: NDArray[np.int64]) -> _Cells:
    """The cells ``rows`` of ``c``."""
    return dataclasses.replace(
        c,
        **{
            f.name: getattr(c, f.name)[rows]
            for f in dataclasses.fields(c)
            if f.name not in ("rho", "r_xy", "r_th", "half")
        },
    )


def _violated(c: _Cells, a: _Assist) -> NDArray[np.bool_]:
    """Whether each cell's centre state is provably in ``S`` with no bounded input meeting the
    filter's rows there: its rows from the nodes' Taylor data, each relaxed by its error (and a
    rear row whose use is in doubt dropped), still infeasible (:func:`feasible_rows`)."""
    p = a.pts
    in_s = (c.hc[:, p.learned] - c.eh[:, p.learned] >= a.level).all(axis=1)
    rows = np.stack([c.ge, p.ahead * c.gp], axis=-1)  # (n, K, 2)
    reach = np.max(np.abs(np.stack([a.u_min, a.u_max])), axis=0)
    d = a.alpha * (a.level - c.hc) - a.alpha * c.eh - c.eg * (reach[0] + p.ahead * reach[1]) - 1e-7
    behind = (
        p.rims[None, :, 0] * np.cos(c.theta)[:, None]
        + p.rims[None, :, 1] * np.sin(c.theta)[:, None]
    )
    sure = (behind < -1e-9) & (c.ge > c.eg)  # a rear row surely in use
    used = ~p.rear[None, :] | sure
    # Only rows some input of the box can fail matter; at most the 6 tightest of them.
    worst = np.minimum(rows[..., 0] * a.u_min[0], rows[..., 0] * a.u_max[0]) + np.minimum(
        rows[..., 1] * a.u_min[1], rows[..., 1] * a.u_max[1]
    )
    need = used & (worst < d)
    slack = np.where(need, worst - d, np.inf)
    k = min(int(need.sum(axis=1).max(initial=0)), VIOLATION_ROWS)
    if k == 0:
        return np.zeros(len(d), bool)
    order = np.argsort(slack, axis=1)[:, :k]
    pick = np.take_along_axis
    cc = pick(rows, order[..., None], axis=1)
    dd = pick(d, order, axis=1)
    uu = pick(need, order, axis=1)
    return np.asarray(in_s & ~feasible_rows(cc, dd, uu, a.u_min, a.u_max))


# ---- exact rows at states ----------------------------------------------------------------------


def _rows(
    model: SafetyModel, a: _Assist, states: Array
) -> tuple[Array, Array, NDArray[np.bool_], Array]:
    """The filter's rows at states ``(N, 3)``: ``C (N, K, 2)``, ``d (N, K)``, ``used (N, K)`` and
    ``h (N, K)``, as :meth:`casl.SafetyFilter._constraints` builds them."""
    p = a.pts
    cos, sin = np.cos(states[:, 2]), np.sin(states[:, 2])
    heading = np.stack([cos, sin], axis=-1)  # (N, 2)
    left = np.stack([-sin, cos], axis=-1)
    pts = states[:, None, :2] + p.ahead[None, :, None] * heading[:, None, :] + p.rims[None]
    flat = pts.reshape(-1, 2)
    w = rbf_features(flat, model.centers, model.kernel_widths)  # one kernel matrix for h, grad
    h = (w @ model.theta + model.bias).reshape(pts.shape[:2])
    w *= model.theta / model.kernel_widths**2
    g = (w @ model.centers - w.sum(axis=1, keepdims=True) * flat).reshape(pts.shape)
    c = np.stack(
        [np.einsum("nkp,np->nk", g, heading), p.ahead * np.einsum("nkp,np->nk", g, left)], axis=-1
    )
    behind = p.rims @ heading.T < 0.0  # (K, N)
    used: NDArray[np.bool_] = np.asarray(~p.rear[None, :] | (behind.T & (c[..., 0] > 0.0)))
    return c, a.alpha * (a.level - h), used, h


def feasible_rows(
    c: Array, d: Array, used: NDArray[np.bool_], u_min: Array, u_max: Array
) -> NDArray[np.bool_]:
    """Whether some ``u`` of the box meets ``c_k . u >= d_k`` for every used row, per state:
    ``c (N, K, 2)``, ``d``, ``used (N, K)``. Exact: a non-empty polygon has a vertex where two
    lines (box edges or rows) cross, so some such crossing meets every row."""
    n, k = d.shape
    tol = 1e-9 * (1.0 + np.abs(d))
    dd = np.where(used, d, -np.inf)
    cc = np.where(used[..., None], c, 0.0)
    corners = np.array(
        [[u_min[0], u_min[1]], [u_min[0], u_max[1]], [u_max[0], u_min[1]], [u_max[0], u_max[1]]]
    )
    cand = [np.broadcast_to(corners, (n, 4, 2))]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in (0, 1):  # a row's line on a box edge u[axis] = bound
            for bound in (u_min[axis], u_max[axis]):
                other = (dd - cc[..., axis] * bound) / cc[..., 1 - axis]
                pt = np.empty((n, k, 2))
                pt[..., axis] = bound
                pt[..., 1 - axis] = other
                cand.append(pt)
        i, j = np.triu_indices(k, 1)
        a0, a1, b0, b1 = cc[:, i, 0], cc[:, i, 1], cc[:, j, 0], cc[:, j, 1]
        det = a0 * b1 - a1 * b0
        di, dj = dd[:, i], dd[:, j]
        cand.append(np.stack([(di * b1 - dj * a1) / det, (a0 * dj - b0 * di) / det], axis=-1))
    pts = np.concatenate(cand, axis=1)  # (N, P, 2)
    span = np.abs(u_max - u_min) * 1e-9 + 1e-12
    inside = np.all(np.isfinite(pts), axis=-1) & np.all(
        (pts >= u_min - span) & (pts <= u_max + span), axis=-1
    )
    pts = np.minimum(np.maximum(np.nan_to_num(pts), u_min), u_max)
    slack = np.einsum("nkm,npm->npk", cc, pts) - dd[:, None, :]  # (N, P, K)
    ok = np.all(slack >= -tol[:, None, :], axis=-1) & inside
    return ok.any(axis=1)


# ---- verify ------------------------------------------------------------------------------------


def _check(model: SafetyModel, world: World) -> Unicycle:
    """The model must be the wheelchair's and have been learned in this world."""
    dyn = model.dynamics_model()
    if not isinstance(dyn, Unicycle):
        raise InvalidConfig(
            f"the worlds are driven by the wheelchair (unicycle dynamics); this model was learned "
            f"for {model.dynamics!r}"
        )
    xmin, xmax, ymin, ymax = world.bounds
    c = model.centers
    if not (
        c[:, 0].max() >= xmin
        and c[:, 0].min() <= xmax
        and c[:, 1].max() >= ymin
        and c[:, 1].min() <= ymax
    ):
        raise InvalidConfig(
            f"the model's h lives on x {c[:, 0].min():.2f}..{c[:, 0].max():.2f}, y "
            f"{c[:, 1].min():.2f}..{c[:, 1].max():.2f}, off world {world.name!r}'s floor "
            f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}]"
        )
    for failure in (model.info.get("evidence") or {}).get("failures", []):
        contact = np.asarray(failure.get("contact", []), float).reshape(-1)
        if contact.shape != (2,):
            continue
        gap = float(world.clearance(contact[None])[0])
        if abs(gap) > EVIDENCE_TOLERANCE + float(np.max(model.points.anchors[:, 0])):
            raise InvalidConfig(
                f"the model's failed run {failure.get('id')!r} touched something at "
                f"({contact[0]:.2f}, {contact[1]:.2f}), {gap:.2f} m from every surface of world "
                f"{world.name!r}: it was learned in another world"
            )
    return dyn


def _memory(world: World, cfg: VerifyConfig, reach: float) -> tuple[int, float]:
    xmin, xmax, ymin, ymax = world.bounds
    top = math.ceil((xmax - xmin) / cfg.cell) * math.ceil((ymax - ymin) / cfg.cell)
    f = cfg.floor
    floor = ((xmax - xmin + 2 * reach) / f + 2) * ((ymax - ymin + 2 * reach) / f + 2)
    return top * cfg.headings, (top * cfg.headings * BYTES_PER_CELL + floor * 400) / 1e6


def verify(
    model: SafetyModel,
    world: World,
    config: VerifyConfig | None = None,
    *,
    dataset: Any = None,
    filter_config: FilterConfig | None = None,
) -> Verification:
    """Verify the assist ``casl.SafetyFilter(model)`` (or with ``filter_config``) on ``world``'s
    floor (module docstring). ``dataset``: the training data, to report all its margins
    (without it, those of the contacts the model file records)."""
    t_start = time.perf_counter()
    cfg = config or VerifyConfig()
    dyn = _check(model, world)
    flt = SafetyFilter(model, config=filter_config)
    bp = model.points
    if np.any(bp.anchors[:, 1] != 0) or np.any(bp.anchors[:, 0] < 0):
        raise InvalidConfig("verify needs barrier anchors on the chair's axis, ahead of the axle")
    pts = _Points(bp.anchors[:, 0].copy(), bp.rims.copy(), bp.learned.copy(), bp.rear_flags.copy())
    reach = float(np.max(pts.ahead + np.hypot(*pts.rims.T)))
    n_cells, mb = _memory(world, cfg, reach)
    if mb > cfg.memory_mb:
        raise InvalidConfig(
            f"a {cfg.cell:g} m grid of world {world.name!r} has {n_cells:,} cells and would need "
            f"about {mb:,.0f} MB (limit {cfg.memory_mb:,.0f} MB): use a larger cell"
        )
    a = _Assist(
        flt.alpha,
        flt.level,
        flt.u_min,
        flt.u_max,
        pts,
        _candidates(flt.u_min, flt.u_max),
        _tail(model),
    )
    xmin, xmax, ymin, ymax = world.bounds
    s = cfg.cell
    pad = reach + 2 * s
    floor = _Floor(
        model, np.array([xmin - pad, ymin - pad]), np.array([xmax + pad, ymax + pad]), cfg.floor
    )
    a = dataclasses.replace(a, tail=a.tail + 3 * floor.tail)  # the nodes' values are sums too
    nx, ny, nt = math.ceil((xmax - xmin) / s), math.ceil((ymax - ymin) / s), cfg.headings
    dth = 2 * np.pi / nt
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    xy = np.column_stack([xmin + s * gi.ravel(), ymin + s * gj.ravel()])
    learned = _learned(pts)
    if not np.any(learned.ahead):  # S has no heading: find the cells outside it once
        flat = np.column_stack([xy, np.full(len(xy), -np.pi)])
        hhi = _square_range(floor, learned, flat, s, 2 * np.pi)
        out2d = (hhi < a.level).any(axis=1)
    else:
        out2d = np.zeros(len(xy), bool)

    leaves_lo: list[Array] = []
    leaves_level: list[NDArray[np.int64]] = []
    leaves_status: list[NDArray[np.int8]] = []
    leaves_witness: list[Array] = []
    outside = np.column_stack(
        [np.repeat(xy[out2d], nt, axis=0), np.tile(-np.pi + dth * np.arange(nt), int(out2d.sum()))]
    )
    leaves_lo.append(outside)
    leaves_status.append(np.full(len(outside), OUTSIDE, np.int8))
    leaves_level.append(np.zeros(len(outside), np.int64))
    leaves_witness.append(np.full((len(outside), 3), np.nan))
    inside = xy[~out2d]
    todo = np.column_stack(
        [np.repeat(inside, nt, axis=0), np.tile(-np.pi + dth * np.arange(nt), len(inside))]
    )
    side, width = s, dth
    base = None
    best: NDArray[np.int64] | None = None
    # The squares' bounds of h over the top cells' boxes, one heading sector at a time; the
    # children's boxes lie in their parent's, so they inherit them.
    hsq = np.empty((len(todo), len(pts.ahead)))
    for t in range(nt):
        hsq[t::nt] = _square_range(floor, pts, todo[t::nt], s, dth)
    for level in range(cfg.levels + 1):
        if not len(todo):
            break
        reach_l = (floor.f + side) / math.sqrt(2) + float(pts.ahead.max()) * width / 2
        pack = _Pack(floor, reach_l, base)
        base = pack.fields
        st = np.full(len(todo), UNKNOWN, np.int8)
        witness = np.full((len(todo), 3), np.nan)
        chosen = np.zeros((len(todo), TRIES), np.int64)
        for part in _chunks(len(todo), CHUNK):
            st[part], witness[part], chosen[part], hsq[part] = _decide(
                pack,
                a,
                todo[part],
                side,
                width,
                None if best is None else best[part],
                HEADING_SPLITS if level < cfg.levels else 0,
                hsq[part],
            )
        last = level == cfg.levels
        done = st != UNKNOWN if not last else np.ones(len(todo), bool)
        leaves_lo.append(todo[done])
        leaves_status.append(st[done])
        leaves_level.append(np.full(int(done.sum()), level, np.int64))
        leaves_witness.append(witness[done])
        if last:
            break
        todo = _split(todo[~done], side, width)
        best = np.repeat(chosen[~done], 8, axis=0)
        hsq = np.repeat(hsq[~done], 8, axis=0)
        side, width = side / 2, width / 2

    lo = np.concatenate(leaves_lo)
    lev = np.concatenate(leaves_level)
    size = np.column_stack([s / 2.0**lev, s / 2.0**lev, dth / 2.0**lev])
    fs_mask, fs_flags = _false_safe(model, world, floor, a, cfg, dyn.radius, lo, size)
    regions, area = _regions(fs_mask, xmin, ymin, s / 2**cfg.levels)
    return Verification(
        world=world.name,
        lo=lo,
        hi=lo + size,
        status=np.concatenate(leaves_status),
        false_safe=fs_flags,
        witness=np.concatenate(leaves_witness),
        false_safe_area=area,
        regions=regions,
        alpha=a.alpha,
        level=a.level,
        u_min=tuple(a.u_min.tolist()),
        u_max=tuple(a.u_max.tolist()),
        config=cfg,
        seconds=time.perf_counter() - t_start,
        floor_mask=fs_mask,
        origin=(float(xmin), float(ymin)),
        margins=margins(model, dataset),
    )


def _chunks(n: int, size: int) -> list[slice]:
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _false_safe(
    model: SafetyModel,
    world: World,
    floor: _Floor,
    a: _Assist,
    cfg: VerifyConfig,
    radius: float,
    lo: Array,
    size: Array,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The false-safe floor on the finest grid ``(nx 2^L, ny 2^L)``, and each leaf's flag.

    A cell may be false-safe when it is not provably outside and the footprint's clearance may be
    below the radius somewhere in it. Bisected to ``min_cell``; with learned points that turn with
    the heading (a look-ahead point) over the headings too."""
    xmin, xmax, ymin, ymax = world.bounds
    s, levels, nt = cfg.cell, cfg.levels, cfg.headings
    learned = _learned(a.pts)
    turning = bool(np.any(learned.ahead != 0))
    nth = nt if turning else 1
    dth = 2 * np.pi / nth
    nx, ny = math.ceil((xmax - xmin) / s), math.ceil((ymax - ymin) / s)
    fine = 2**levels
    mask = np.zeros((nx * fine, ny * fine, nth * fine if turning else 1), bool)
    gi, gj, gt = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nth), indexing="ij")
    todo = np.column_stack(
        [xmin + s * gi.ravel(), ymin + s * gj.ravel(), -np.pi + dth * gt.ravel()]
    )
    side, width = s, dth
    for level in range(levels + 1):
        if not len(todo):
            break
        if turning:  # the boxes turn with each cell's heading: one sector at a time
            hhi = np.empty((len(todo), len(learned.ahead)))
            sector = np.floor((todo[:, 2] + np.pi) / width + 0.5).astype(np.int64)
            order = np.argsort(sector, kind="stable")
            cuts = np.flatnonzero(np.diff(sector[order])) + 1
            for group in np.split(order, cuts):
                hhi[group] = _square_range(floor, learned, todo[group], side, width)
        else:
            hhi = _square_range(floor, learned, todo, side, width)
        maybe_in = (hhi >= a.level).all(axis=1)
        centre = todo[:, :2] + side / 2
        near = world.clearance(centre) - side / math.sqrt(2) < radius
        flagged = todo[maybe_in & near]
        if level == levels:
            step = s / fine
            i = np.floor((flagged[:, 0] - xmin) / step + 0.5).astype(np.int64)
            j = np.floor((flagged[:, 1] - ymin) / step + 0.5).astype(np.int64)
            k = (
                np.floor((flagged[:, 2] + np.pi) / width + 0.5).astype(np.int64)
                if turning
                else np.zeros(len(i), np.int64)
            )
            mask[i, j, k] = True
            break
        todo = _split(flagged, side, width)
        if not turning:
            todo = todo[::2]  # no heading to bisect
        side, width = side / 2, width / 2
    # Each leaf (aligned on its level's grid): any flagged fine cell within it, read off the
    # mask reduced by blocks of the leaf's size.
    flags = np.zeros(len(lo), bool)
    step = s / fine
    block = np.round(size[:, 0] / step).astype(np.int64)
    for n in np.unique(block).tolist():
        sel = block == n
        nk = n if turning else 1
        reduced: NDArray[np.bool_] = np.asarray(
            mask.reshape(mask.shape[0] // n, n, mask.shape[1] // n, n, mask.shape[2] // nk, nk).any(
                axis=(1, 3, 5)
            )
        )
        i = np.floor((lo[sel, 0] - xmin) / (n * step) + 0.5).astype(np.int64)
        j = np.floor((lo[sel, 1] - ymin) / (n * step) + 0.5).astype(np.int64)
        k = (
            np.floor((lo[sel, 2] + np.pi) / (nk * dth / fine) + 0.5).astype(np.int64)
            % reduced.shape[2]
            if turning
            else np.zeros(int(sel.sum()), np.int64)
        )
        flags[sel] = reduced[i, j, k]
    return np.asarray(mask.any(axis=2)), flags


def _regions(
    mask: NDArray[np.bool_], xmin: float, ymin: float, step: float
) -> tuple[tuple[Region, ...], float]:
    """Connected false-safe regions, largest first, and their total area."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return (), 0.0
    found = ndimage.find_objects(labels)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    regions = [
        Region(
            (xmin + sl[0].start * step, ymin + sl[1].start * step),
            (xmin + sl[0].stop * step, ymin + sl[1].stop * step),
            float(sizes[i] * step * step),
        )
        for i, sl in enumerate(found)
    ]
    regions.sort(key=lambda r: -r.area)
    return tuple(regions), float(mask.sum() * step * step)


__all__ = [
    "STATUSES",
    "VERIFICATION_FORMAT",
    "Margins",
    "Region",
    "Verification",
    "VerifyConfig",
    "Worst",
    "feasible_rows",
    "margins",
    "verify",
]
