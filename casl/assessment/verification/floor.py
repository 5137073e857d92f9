"""The floor grid (:class:`_Floor`): ``h`` and its derivatives at its nodes, bounded over each
node's square, and what cells read of them (:func:`_square_range`, :class:`_Pack`).

``h = sum_i theta_i exp(-|p - c_i|^2 / 2 sigma_i^2) + b`` is separable in ``x`` and ``y``, so ``h``
and its derivatives up to the third at every node of a grid of step ``f`` (a quarter of the cell)
are matrix products: where each width's centres lie on a lattice (the learner's), two small
products per term over every centre (:func:`_tensor_sums`); elsewhere a few per tile of the grid,
over the centres within 8 widths of the tile (the rest bounded: ``tail``, :func:`_tiled_sums`).
Over the node's square ``||D^3 h|| <= ||D^3 h(node)||_F + Q f / sqrt 2`` with ``Q`` a bound of
the fourth derivative. Of one Gaussian, at ``z = (p - c_i) / sigma_i``
(``|z| = s``), the fourth derivative along a unit ``u`` is ``He_4(u . z) exp(-s^2 / 2) /
sigma_i^4`` (``He_4(t) = t^4 - 6 t^2 + 3``), and a symmetric tensor's norm is its largest value on
one unit vector, so ``||D^4 phi_i|| = max_{|t| <= s} |He_4(t)| exp(-s^2 / 2) / sigma_i^4 <= 3.74
exp(-r^2 / 4 sigma_i^2) / sigma_i^4`` at every point of the square, ``r`` the least distance from
the square to ``c_i``; summed with ``|theta_i|`` (separable again); then ``||Hess h|| <= ||Hess
h(node)|| + ||D^3 h|| f / sqrt 2``, and ``h`` is bounded from its value, gradient and that Hessian
bound. ``M`` and ``T`` of a level are running maxima over the squares a cell's points can reach;
``h`` over a top cell's boxes is also bounded by the extremes of the squares covering them (running
extremes per heading sector, :func:`_square_range`), which its children inherit. The filter sums
only the centres within 6 widths of the chair; what it leaves out is added to the errors as well.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from casl.assessment.verification.assist import _Points
from casl.assessment.verification.grid import _angle_range
from casl.core.kernel import Array, tensor_grids
from casl.core.model import SafetyModel

FOURTH = 3.74  # >= sup_s max_{|t| <= s} |He_4(t)| exp(-s^2 / 4) = 3.7399 (at s = 3.42)
NEAR, FAR = 8.0, 12.0  # [widths] centres the floor's values and its fourth-derivative bound sum
TILE = 32  # floor nodes per side of a tile (each summed over the centres near it)


class _Floor:
    """``h``, ``grad h`` at the nodes of a grid of step ``f``, and over each node's square the
    bounds ``hlo <= h <= hhi`` and ``||Hess h|| <= hess`` (module docstring). Arrays ``[a, b]``:
    node ``(x0 + a f, y0 + b f)``."""

    def __init__(
        self, model: SafetyModel, lo: Array, hi: Array, f: float, *, compiled: bool = False
    ):
        self.compiled = (
            compiled  # the cells read it in C (casl.assessment.verification.backend chose)
        )
        self.f = f
        self.x0, self.y0 = float(lo[0]), float(lo[1])
        nx = math.ceil((hi[0] - lo[0]) / f) + 1
        ny = math.ceil((hi[1] - lo[1]) / f) + 1
        self.gx = self.x0 + f * np.arange(nx)
        self.gy = self.y0 + f * np.arange(ny)
        c, th, sg = model.centers, model.theta, model.kernel_widths
        out = _tensor_sums(self.gx, self.gy, c, th, sg, f)
        tail = 0.0  # every centre summed
        if out is None:
            out = _tiled_sums(self.gx, self.gy, c, th, sg, f)
            tail = _tail_of(th, sg)
        # In place on the sums' own arrays, which are large (every node of the floor): the
        # gradient and Hessian stay views of them, field by field for the pack (_Pack).
        h = out[0]
        h += model.bias
        hx, hy, hxx, hxy, hyy, hxxx, hxxy, hxyy, hyyy = out[1:10]
        reach = f / math.sqrt(2)  # node to the square's corners
        # ||D^3 h|| <= sqrt(hxxx^2 + 3 hxxy^2 + 3 hxyy^2 + hyyy^2) + h_t reach + 2 tail over the
        # square, with h_t = out[10] + tail bounding the fourth derivative there
        third = np.multiply(hxxx, hxxx)
        part = np.multiply(hxxy, hxxy)
        part *= 3
        third += part
        np.multiply(hxyy, hxyy, out=part)
        part *= 3
        third += part
        np.multiply(hyyy, hyyy, out=part)
        third += part
        np.sqrt(third, out=third)
        h_t = out[10]
        h_t += tail
        h_t *= reach
        third += h_t
        third += 2 * tail
        # ||Hess h|| <= |hxx + hyy| / 2 + hypot((hxx - hyy) / 2, hxy) + ||D^3 h|| reach + 2 tail
        hess = np.add(hxx, hyy)
        np.abs(hess, out=hess)
        hess /= 2
        np.subtract(hxx, hyy, out=part)
        part /= 2
        np.hypot(part, hxy, out=part)
        hess += part
        np.multiply(third, reach, out=part)
        hess += part
        hess += 2 * tail
        # |h - h(node)| <= (|hx| + |hy|) f / 2 + ||Hess h|| f^2 / 4 + tail over the square
        slope = np.abs(hx)
        np.abs(hy, out=part)
        slope += part
        slope *= f
        slope /= 2
        np.multiply(hess, f, out=part)
        part *= f
        part /= 4
        slope += part
        slope += tail
        self.h = h
        self.grad = np.moveaxis(out[1:3], 0, -1)  # (nx, ny, 2)
        self.hessian = np.moveaxis(out[3:6], 0, -1)  # (nx, ny, 3): xx, xy, yy at the node
        self.third = third  # >= ||D^3 h|| over the square
        self.hlo, self.hhi, self.hess = h - slope, h + slope, hess
        self.shape = h.shape
        self.tail = tail  # >= the error of h, grad h, Hess h at a node (the centres left out)

    def index(self, x: Array, axis: int, *, side: float = 0.0) -> NDArray[np.int64]:
        """The square holding coordinate ``x`` (``side`` -1 / +1: rounding outward). The grid
        reaches past every barrier point of a state on the floor, so no index falls off it."""
        o = self.x0 if axis == 0 else self.y0
        return np.floor((x - o) / self.f + (0.5 + side * 1e-7)).astype(np.int64)


def _tiled_sums(gx: Array, gy: Array, c: Array, th: Array, sg: Array, f: float) -> Array:
    """``h - b``, its derivatives (:data:`_TERMS`) and the fourth derivative's bound ``(11, nx,
    ny)`` at the nodes ``gx`` x ``gy``, by tiles of the grid, each from the centres within
    ``NEAR`` (``FAR`` for the fourth derivative's slower bound) widths of it; the rest add less
    than :func:`_tail_of` to any value or bound."""
    s2 = sg * sg
    nx, ny = len(gx), len(gy)
    fx, fy = _factors(gx, c[:, 0], s2, f, th), _factors(gy, c[:, 1], s2, f)
    out = np.zeros((11, nx, ny))
    near, far = NEAR * float(sg.max()), FAR * float(sg.max())
    for i0 in range(0, nx, TILE):
        i1 = min(i0 + TILE, nx)
        ox = np.maximum(gx[i0] - c[:, 0], c[:, 0] - gx[i1 - 1])
        for j0 in range(0, ny, TILE):
            j1 = min(j0 + TILE, ny)
            oy = np.maximum(gy[j0] - c[:, 1], c[:, 1] - gy[j1 - 1])
            m = np.flatnonzero((ox <= near) & (oy <= near))
            xs = [x[i0:i1, m] for x in fx[:4]]
            ys = [y[j0:j1, m].T for y in fy[:4]]
            for k, (p, q) in enumerate(_TERMS):
                out[k, i0:i1, j0:j1] = xs[p] @ ys[q]
            m = np.flatnonzero((ox <= far) & (oy <= far))
            out[10, i0:i1, j0:j1] = fx[4][i0:i1, m] @ fy[4][j0:j1, m].T
    return out


def _tensor_sums(gx: Array, gy: Array, c: Array, th: Array, sg: Array, f: float) -> Array | None:
    """What :func:`_tiled_sums` gives, summed over every centre, where the centres of each width
    lie on a tensor grid (columns ``X_a``, rows ``Y_b``, as the learner's lattices do): there ``h
    - b = E_x Theta E_y'`` with ``E_x[i, a] = exp(-(x_i - X_a)^2 / 2 sigma^2)`` and ``Theta[a, b]``
    the weight of the centre at ``(X_a, Y_b)`` (0 where there is none), and each derivative
    likewise with the factors' derivatives: two small products per term instead of one per tile
    with hundreds of centres, and no centre left out. ``None`` where that costs more for some
    width (scattered centres: their grid has as many columns and rows as centres)."""
    grids = tensor_grids(c, th, sg)
    if grids is None:  # two centres at one place
        return None
    # Any centres lie on the grid of their own coordinates; it pays where the two products (x
    # then y) cost less than summing each node over the width's centres, as the learner's
    # lattices do (a few dozen columns and rows for hundreds of centres).
    if any(
        len(xs) * len(ys) / len(gy) + len(ys) > np.count_nonzero(sg == sigma)
        for sigma, xs, ys, _ in grids
    ):
        return None
    out = np.empty((11, len(gx), len(gy)))
    for n_group, (sigma, xs, ys, theta) in enumerate(grids):
        s2 = sigma * sigma
        # the factors of the columns and of the rows; the weights are the middle matrix
        fx, fy = _factors(gx, xs, s2, f), _factors(gy, ys, s2, f)
        left = [x @ theta for x in fx[:4]]  # (nx, rows) each
        bound = fx[4] @ (np.abs(theta) * (FOURTH / (s2 * s2)))
        terms = [(left[p], fy[q]) for p, q in _TERMS] + [(bound, fy[4])]
        for k, (a, b) in enumerate(terms):
            if n_group == 0:
                np.matmul(a, b.T, out=out[k])
            else:
                out[k] += a @ b.T
    return out


def _factors(
    g: Array, x: Array, s2: Array | float, f: float, th: Array | None = None
) -> list[Array]:
    """The one-axis factors of ``h``'s terms and their derivatives at the coordinates ``g``, one
    column per centre coordinate ``x``: ``exp(-d^2 / 2 sigma^2)``, its first, second and third
    derivatives' factors, and the fourth derivative bound's ``exp(-s^2 / 4)`` factor; with the
    weights ``th`` (one axis of each centre carries them) times ``theta``, and the bound's times
    ``|theta| FOURTH / sigma^4``."""
    d = x[None, :] - g[:, None]
    e = np.exp(d * d / (-2 * s2))
    far = np.exp(np.maximum(np.abs(d) - f / 2, 0) ** 2 / (-4 * s2))
    if th is not None:
        e, far = e * th, far * (np.abs(th) * FOURTH / (s2 * s2))
    return [e, e * d / s2, e * (d * d / s2 - 1) / s2, e * (d**3 / s2 - 3 * d) / (s2 * s2), far]


# Which x and y factors (of :func:`_factors`) make h and each derivative: (x order, y order).
_TERMS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2), (0, 3))


def _tail_of(theta: Array, widths: Array) -> float:
    """A bound of what the centres farther than ``NEAR`` widths from a node add to ``h`` or any of
    its derivatives up to the third there (``(s^3 + 3 s) exp(-s^2 / 2) / sigma^3`` and its
    lower orders fall for ``s >= NEAR``), plus what those farther than ``FAR`` add to the fourth
    derivative's bound."""
    s = NEAR
    scale = np.maximum.reduce(
        [np.ones_like(widths), s / widths, (s * s + 1) / widths**2, (s**3 + 3 * s) / widths**3]
    )
    near = np.sum(np.abs(theta) * scale) * math.exp(-s * s / 2)
    far = np.sum(np.abs(theta) * FOURTH / widths**4) * math.exp(-FAR * FAR / 4)
    return float(near + far)


Extremes = dict[tuple[int, int, bool], Array]  # running extremes by (window, learned)


def _square_range(
    floor: _Floor,
    pts: _Points,
    lo: Array,
    side: float,
    dth: float,
    extremes: Extremes | None = None,
) -> Array:
    """For cells ``lo (n, 3)`` of one heading sector on a grid of whole squares: over each
    point's box, the largest ``h`` of a learned point (what puts a cell outside ``S``) and the
    least of the others (what lets the chair stop), ``(n, K)``, from the floor's squares (each
    square's own bounds, tight where the derivative bounds over a whole box are not). Running
    extremes of each window size once (``scipy.ndimage``), read at each box's first square;
    windows are the widest of each point, so they cover every box (the compiled backend reads
    each window's extreme off its squares instead,
    :func:`casl.assessment.verification.backend.square_range`: the same values, and no array of the
    whole floor per window size). ``extremes``: the running extremes of ``floor`` already computed,
    shared by callers (the heading sectors' cells share most of their windows: on paper 16 of 76 are
    distinct); threads may both compute one, the same array."""
    if not len(lo):
        return np.empty((0, len(pts.ahead)))
    ahead = pts.ahead[None, :]
    (cmin, cmax), (smin, smax) = _heading_ranges(pts, lo, dth)
    ax0, ax1 = ahead * cmin[:, None], ahead * cmax[:, None]
    ay0, ay1 = ahead * smin[:, None], ahead * smax[:, None]
    a0 = floor.index(lo[:, :1] + ax0 + pts.rims[:, 0], 0, side=-1)
    b0 = floor.index(lo[:, 1:2] + ay0 + pts.rims[:, 1], 1, side=-1)
    wa = (floor.index(lo[:, :1] + side + ax1 + pts.rims[:, 0], 0, side=1) - a0).max(axis=0) + 1
    wb = (floor.index(lo[:, 1:2] + side + ay1 + pts.rims[:, 1], 1, side=1) - b0).max(axis=0) + 1
    out = np.empty(a0.shape)
    cache: Extremes = {} if extremes is None else extremes
    for k in range(a0.shape[1]):
        key = (int(wa[k]), int(wb[k]), bool(pts.learned[k]))
        if key not in cache:
            arr, op = (floor.hhi, max) if key[2] else (floor.hlo, min)
            cache[key] = _running(arr, key[:2], op)
        out[:, k] = cache[key][a0[:, k], b0[:, k]]
    return out


def _heading_ranges(pts: _Points, lo: Array, dth: float) -> tuple[tuple[Array, Array], ...]:
    """The ranges of ``cos`` and ``sin`` over each cell's headings ``[lo_th, lo_th + dth]`` (zeros
    where no point is ahead of the axle: the boxes do not turn)."""
    if np.any(pts.ahead):
        cos = _angle_range(lo[:, 2], lo[:, 2] + dth, 0.0)
        sin = _angle_range(lo[:, 2], lo[:, 2] + dth, np.pi / 2)
        return cos, sin
    zero = np.zeros(len(lo))
    return (zero, zero), (zero, zero)


def _running(arr: Array, window: tuple[int, int], op: Any) -> Array:
    """``op`` over ``arr[a : a + wa, b : b + wb]`` at every ``[a, b]`` (the edge repeated)."""
    f1 = ndimage.minimum_filter1d if op is min else ndimage.maximum_filter1d
    out = arr
    for axis, w in enumerate(window):
        if w > 1:
            out = f1(out, w, axis=axis, origin=-(w // 2), mode="nearest")
    return out


# Rows of :class:`_Pack`'s fields: the one place of their order (_cells.pyx reads them by name).
_H, _GX, _GY, _HXX, _HXY, _HYY, _THIRD, _M, _T = range(9)


class _Pack:
    """The floor's node values of one level, field by field ``(9, nodes)`` for one gather per
    (cell, point): ``h``, ``grad h``, ``Hess h`` (xx, xy, yy) at the node, ``||D^3 h||`` over the
    node's square, and the largest ``||Hess h||`` (``M``) and ``||D^3 h||`` (``T``) over the
    squares within ``reach`` of the node (sliding maxima: every barrier point of a cell of this
    level lies within ``reach`` of the node its centre's point is taken at). ``base``: the pack of
    the level before, whose fields this one takes over; ``maxima``: ``M`` and ``T`` computed
    ahead (:func:`_maxima`)."""

    def __init__(
        self,
        floor: _Floor,
        reach: float,
        base: Array | None = None,
        maxima: tuple[Array, Array] | None = None,
    ):
        self.fields = np.empty((9, floor.h.size)) if base is None else base
        if base is None:
            self.fields[_H] = floor.h.ravel()
            self.fields[_GX : _GY + 1] = np.moveaxis(floor.grad, -1, 0).reshape(2, -1)
            self.fields[_HXX : _HYY + 1] = np.moveaxis(floor.hessian, -1, 0).reshape(3, -1)
            self.fields[_THIRD] = floor.third.ravel()
        self.fields[_M], self.fields[_T] = _maxima(floor, reach) if maxima is None else maxima
        self.floor = floor


def _maxima(floor: _Floor, reach: float) -> tuple[Array, Array]:
    """:class:`_Pack`'s ``M`` and ``T`` fields for ``reach`` (computed ahead, beside other work)."""
    w = 2 * math.ceil(reach / floor.f + 0.5) + 1
    hess = ndimage.maximum_filter(floor.hess, size=w, mode="nearest").ravel()
    return hess, ndimage.maximum_filter(floor.third, size=w, mode="nearest").ravel()
