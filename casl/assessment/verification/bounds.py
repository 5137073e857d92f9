"""Bounds over whole state cells, from the floor's node Taylor data at each cell's centre state:
of ``h`` at each barrier point, of each row of the barrier condition for given inputs, a
single-precision screen of the candidates, and the rows that need no bound.

A row is expanded about the cell's centre state ``x0`` from the floor node nearest each point
``p_k(x0)`` (:func:`_expand`): its value and state gradient there are linear in ``u``, and its
state second derivative over the cell is bounded through ``M >= ||Hess h||``, ``T >= ||D^3 h||``
and ``G >= |grad h|`` over the points' box (:func:`_row_bounds`):

    g_k >= g_k(x0) - |d g_k / dx| s / 2 - |d g_k / dy| s / 2 - |d g_k / dheading| dth / 2
           - ((T |Du| + alpha M) rho^2 + 2 M |Du| r_xy r_th + (3 M l |Du| + G |Du| + alpha
           G l) r_th^2) / 2

(``Du = (v, l omega)``, ``l`` the point's look-ahead, ``r_xy`` half the cell's diagonal, ``r_th =
dth / 2``, ``rho = r_xy + l r_th``; the node's Taylor errors added), second order in the cell's
size; or of first order, ``grad h(p0) . w(theta0) - (M rho + |grad h| r_th) |Du| + alpha (min h -
level)``; the larger.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from casl.assessment.verification.assist import _Assist
from casl.assessment.verification.floor import _GX, _GY, _H, _HXX, _HXY, _HYY, _M, _T, _THIRD, _Pack
from casl.assessment.verification.grid import _angle_range
from casl.core.kernel import Array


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
    pack: _Pack, a: _Assist, lo: Array, side: float, dth: float
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """For the centre state of each cell (lower corners ``lo (n, 3)``, sides ``side`` and
    ``dth``): its heading, ``cos`` and ``sin`` ``(n, 1)``, each barrier point's offset ``(dx,
    dy)`` from its nearest floor node ``(n, K)``, and that node's Taylor data ``(9, n, K)``."""
    floor, p = pack.floor, a.pts
    theta = lo[:, 2] + dth / 2
    cos, sin = np.cos(theta)[:, None], np.sin(theta)[:, None]
    px = lo[:, :1] + side / 2 + p.ahead * cos + p.rims[:, 0]
    py = lo[:, 1:2] + side / 2 + p.ahead * sin + p.rims[:, 1]
    ia = np.floor((px - floor.x0) / floor.f + 0.5).astype(np.int64)
    ib = np.floor((py - floor.y0) / floor.f + 0.5).astype(np.int64)
    dx = px - (floor.x0 + floor.f * ia)
    dy = py - (floor.y0 + floor.f * ib)
    r = np.take(pack.fields, ia * floor.shape[1] + ib, axis=1)
    return theta, cos, sin, dx, dy, r


def _expand(pack: _Pack, a: _Assist, lo: Array, side: float, dth: float) -> _Cells:
    """Taylor data of ``h`` at each barrier point of the centre state of each cell (lower
    corners ``lo (n, 3)``, sides ``side`` and ``dth``): from the nearest floor node ``n``, at
    ``d = p - n`` (``|d|_inf <= f / 2``, inside the node's square, whose ``T_n`` bounds the third
    derivative): ``h(p) = h_n + g_n . d + d H_n d / 2 +- T_n |d|^3 / 6``, ``grad h(p) = g_n + H_n
    d +- T_n |d|^2 / 2``, ``Hess h(p) = H_n +- T_n |d|``."""
    p = a.pts
    theta, cos, sin, dx, dy, r = _at_nodes(pack, a, lo, side, dth)  # (9, n, K)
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
        g=np.sqrt(gx * gx + gy * gy) + eg + m * rho,
        rho=rho,
        r_xy=side / math.sqrt(2),
        r_th=dth / 2,
        half=side / 2,
    )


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
    """A lower bound ``(n, m, K)`` of each row ``g_k(x, u) = grad h(p_k) . w_k + phi(h(p_k) -
    level)`` over each cell, and the rows' values at the centre state (:func:`_linear_row_bounds`).
    Where ``recovery < alpha``, ``phi`` is the larger of its two linear pieces, so each piece
    bounds it below everywhere: each cell and point takes the piece of its centre's side of the
    level (exact there, and the tighter one nearby). Where ``recovery > alpha``, ``phi`` is the
    smaller, and the smaller of the two pieces' bounds bounds it."""
    gains = a.gains
    if len(gains) == 1:
        return _linear_row_bounds(c, a, u, hlo, gains[0])
    alpha, recovery = gains
    if recovery < alpha:
        return _linear_row_bounds(c, a, u, hlo, np.where(c.hc >= a.level, alpha, recovery))
    bound, value = _linear_row_bounds(c, a, u, hlo, alpha)
    other, other_value = _linear_row_bounds(c, a, u, hlo, recovery)
    return np.minimum(bound, other), np.minimum(value, other_value)


def _linear_row_bounds(
    c: _Cells, a: _Assist, u: Array, hlo: Array, gain: float | Array
) -> tuple[Array, Array]:
    """A lower bound ``(n, m, K)`` of each row ``g_k(x, u) = grad h(p_k) . w_k + alpha (h(p_k) -
    level)`` with ``alpha = gain`` (a number, or one per cell and point ``(n, K)``) over each
    cell, for each cell's inputs ``u (n, m, 2)``, and the rows' values at the centre state
    (without the node's Taylor errors: a guess); input by input, so that the reductions over
    the points run along contiguous memory. Second order in the cell's size: the row's value
    and state gradient at the centre are linear in ``u`` (exact but for the node's Taylor
    errors), its state second derivative along the cell is at most

        (T |Du| + alpha M) rho^2 + 2 M |Du| r_xy r_theta + (3 M l |Du| + G |Du| + alpha G l)
        r_theta^2

    (``Du = (v, l omega)``, ``rho = r_xy + l r_theta``; ``T``, ``M``, ``G`` bound ``||D^3 h||``,
    ``||Hess h||`` and ``|grad h|`` over the points' box), and a row over a box is at least its
    centre value less the gradient's reach and half that curvature. Or, of first order,
    ``grad h(p0) . w(theta0) - (M rho + |grad h(p0)| r_theta) |Du| + alpha (min h - level)``
    with ``hlo (n, K)`` bounding ``h`` below over the points' boxes: the larger of the two."""
    al, ell = gain, a.pts.ahead  # (K,)
    n, k = c.hc.shape
    v, om = u[..., 0], u[..., 1]  # (n, m)
    du = (ell * ell)[None, None, :] * (om * om)[:, :, None]  # |Du|^2, then |Du| (n, m, K)
    du += (v * v)[:, :, None]
    np.sqrt(du, out=du)
    # Affine in (v, omega): the value, d/dx, d/dy, d/dheading of the row at the centre, their
    # coefficients of (v, omega, 1) taken to each cell's inputs by one product per cell.
    coef = np.empty((n, 3, 4, k))
    for q, terms in enumerate(
        (
            (c.ge, ell * c.gp, al * (c.hc - a.level)),
            (c.hex_, ell * c.hpx, al * c.gx),
            (c.hey, ell * c.hpy, al * c.gy),
            (ell * c.hep + c.gp, ell * ell * c.hpp - ell * c.ge, al * ell * c.gp),
        )
    ):
        for j, term in enumerate(terms):
            coef[:, j, q] = term
    inputs = np.stack([v, om, np.ones_like(v)], axis=2)  # (n, m, 3)
    rows = np.matmul(inputs, coef.reshape(n, 3, 4 * k)).reshape(n, -1, 4, k)
    value, ddx, ddy, ddt = rows.transpose(2, 0, 1, 3)  # each (n, m, K)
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
    bound = value - c.half * (np.abs(ddx) + np.abs(ddy))
    bound -= c.r_th * np.abs(ddt)
    bound -= e1[:, None, :] * du
    bound -= e0[:, None, :]
    slope = c.eg + c.m * c.rho + (np.sqrt(c.gx * c.gx + c.gy * c.gy) + c.eg) * c.r_th
    first = value + (al * (hlo - c.hc))[:, None, :]
    first -= slope[:, None, :] * du
    return np.maximum(bound, first, out=bound), value


def _screen(
    c: _Cells,
    a: _Assist,
    by_input: Array,
    by_cell: Array,
    rows: NDArray[np.int64] | None = None,
    terms: NDArray[np.float32] | None = None,
) -> NDArray[np.float32]:
    """Each candidate's least row over the points at the centre state less its curvature, with
    the rows that need no bound lifted (``by_input (K, U)``, ``by_cell (n, K)``:
    :func:`_penalties`), ``(n, U)`` in single precision: which candidates to bound
    (:func:`_best`, :func:`_row_bounds`). A guess, not a bound. Per point, ``ge v + l gp omega +
    spread (-|Du| / 2) + (phi + by_cell) + by_input`` in that order, one elementwise operation
    at a time (as the compiled screen computes it, so the two choose the same candidates). Of the
    cells ``rows`` of ``c`` if given. ``terms``: the cells' coefficients ``(n, K, 4)`` already
    computed (:func:`_screen_terms`; :func:`casl.assessment.verification.compiled.expand`'s)."""
    if terms is None:
        terms = _screen_terms(c, a, rows)
    elif rows is not None:
        terms = terms[rows]
    v, omega, spread, lift = _screen_inputs(a, by_input)
    n = len(terms)
    guess = np.full((n, len(v)), np.inf, np.float32)
    g, part = np.empty_like(guess), np.empty_like(guess)
    for k in range(terms.shape[1]):  # point by point: (n, U) arrays that stay in the cache
        t = terms[:, k]
        np.multiply(t[:, :1], v, out=g)
        g += np.multiply(t[:, 1:2], omega, out=part)
        g += np.multiply(t[:, 3:4], spread[k], out=part)
        g += (t[:, 2] + by_cell[:, k])[:, None]
        g += lift[k]
        np.minimum(guess, g, out=guess)
    return guess


def _screen_terms(
    c: _Cells, a: _Assist, rows: NDArray[np.int64] | None = None
) -> NDArray[np.float32]:
    """The screen's coefficients of each cell and point ``(n, K, 4)``, single precision: ``ge``,
    ``l gp``, ``phi(h - level)`` and the curvature's spread ``T rho^2 + 2 M r_xy r_th + G
    r_th^2`` (of the cells ``rows`` if given)."""

    def of(x: Array) -> Array:
        return x if rows is None else x[rows]

    terms = np.empty((*of(c.hc).shape, 4), np.float32)
    terms[..., 0] = of(c.ge)
    terms[..., 1] = a.pts.ahead * of(c.gp)
    terms[..., 2] = a.phi(of(c.hc) - a.level)
    terms[..., 3] = of(c.t) * c.rho**2 + 2 * of(c.m) * c.r_xy * c.r_th + of(c.g) * c.r_th**2
    return terms


def _screen_inputs(a: _Assist, by_input: Array) -> tuple[NDArray[np.float32], ...]:
    """What the screen multiplies each point's terms by, single precision: the candidates' ``v``
    and ``omega`` ``(U,)``, ``-|Du| / 2`` per point ``(K, U)`` and ``by_input`` ``(K, U)``."""
    u = a.candidates.astype(np.float32)
    ell = a.pts.ahead.astype(np.float32)
    spread = np.hypot(u[:, 0], ell[:, None] * u[:, 1]) / np.float32(-2)
    return (
        np.ascontiguousarray(u[:, 0]),
        np.ascontiguousarray(u[:, 1]),
        spread,
        np.ascontiguousarray(by_input, dtype=np.float32),
    )


def _best(guess: NDArray[np.float32], m: int) -> NDArray[np.int64]:
    """The ``m`` candidates of largest guess per cell ``(n, m)``, ties to the lower index (NaN
    last): a rule the compiled screen follows too."""
    return np.argsort(-guess, axis=1, kind="stable")[:, :m]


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
    never = np.zeros((len(lo), len(p.ahead)), bool)
    rims = np.flatnonzero(rim_row)  # only their headings matter: the cosines of those alone
    if len(rims):
        angle = np.arctan2(p.rims[rims, 1], p.rims[rims, 0])
        # once per distinct heading: a level's cells share a few dozen
        t0, cell = np.unique(lo[:, 2], return_inverse=True)
        lowest, _ = _angle_range(t0[:, None], t0[:, None] + dth, angle)
        never[:, rims] = lowest[cell] >= 0
    inf = np.float32(np.inf)
    return np.where(exempt, inf, np.float32(0)), np.where(never, inf, np.float32(0))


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
