"""``h`` and ``grad h`` at a few floor points near the chair: the safety filter's hot path.

The filter reads ``h(p) = sum_i theta_i exp(-|p - c_i|^2 / (2 sigma_i^2)) + bias`` and its
gradient at its ``K`` barrier points (at most 16, all within ``reach`` of the axle) once per
step, in a few microseconds. A step is a handful of numpy calls, and on small arrays the fixed
cost of a call (about a microsecond) outweighs its arithmetic, so what counts is the number of
calls. A centre farther than ``CUTOFF`` of its widths from a point adds less than ``1.6e-8
|theta_i|`` there, so only the centres near the chair are summed. Two ways, by how they lie:

* **on a square lattice** (how the learner places the centres of each width,
  :func:`casl.core.kernel.lattice_centers`): the Gaussian factors over the axes, ``exp(k |c_ij -
  p|^2) = e_i(p_x) e_j(p_y)`` with ``e_i(t) = exp(k (x_i - t)^2)``, ``k = -1 / (2 sigma^2)``,
  over a square window of ``n`` lattice columns and rows round the chair (every centre within
  ``reach + CUTOFF sigma`` of it; zero weight where the lattice has no node). With ``Theta`` the
  window's weights and ``X = diag(x_i)``, ``Y = diag(y_j)`` its nodes' coordinates:

      h(p) - bias = e_x' Theta e_y,    dh/dp_x = (e_x' X Theta e_y - p_x (h - bias)) / sigma^2,
                                       dh/dp_y = (e_x' Theta Y e_y - p_y (h - bias)) / sigma^2,

  so one product of the points' ``e_x`` with ``[Theta, X Theta, Theta Y]`` and one with their
  ``e_y`` give ``h`` and the gradient: ``2 n`` exponentials per point instead of ``n^2``. The
  three grids are built once, padded with zeros, so the window is a view (no copy, nothing built
  while driving). For the wheelchair's points (``(x, y) + l_k (cos, sin) + r_k``,
  :class:`FootprintPoints`) every exponent and every coefficient of the barrier rows is a fixed
  linear map of 15 products of the state's coordinates and heading, one matrix product per step
  (:meth:`LocalKernel.footprint_rows`);
* **anywhere else** (a model written by hand, a fit with its own centres): the direct sum over
  the centres within ``reach + CUTOFF sigma_i`` of the chair's grid cell (:class:`_Neighbourhoods`).

Sums agree with the full sum over every centre to the cutoff's ``1.6e-8 |theta|`` and rounding
(``tests/test_local_kernel.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from casl.core.kernel import Array
from casl.core.model import SafetyModel

CUTOFF = 6.0  # widths: a centre farther from a point adds < exp(-18) |theta| = 1.6e-8 |theta|


@dataclass(frozen=True, eq=False)
class FootprintPoints:
    """``K`` floor points at ``(x, y) + ahead_k (cos, sin) + rims_k`` for state ``(x, y,
    heading)``, and the rows the filter needs there: ``(grad h . (cos, sin), ahead_k grad h .
    (-sin, cos), h)`` per point (:meth:`LocalKernel.footprint_rows`)."""

    ahead: Array  # (K,)
    rims: Array  # (K, 2)
    place: Array  # (2K, 5): place @ (x, y, cos, sin, 1) = the points' xs then ys
    maps: list[Array] = field(default_factory=list)  # per lattice: (15, 2 K n + 9 K)


class LocalKernel:
    """``h`` and ``grad h`` at floor points within ``reach`` of the chair (module docstring)."""

    def __init__(self, model: SafetyModel, *, reach: float):
        centres, theta, widths = model.centers, model.theta, model.kernel_widths
        self.bias = float(model.bias)
        self._lattices: list[_Lattice] = []
        rest = np.ones(len(theta), bool)
        for sigma in np.unique(widths).tolist():
            group = np.flatnonzero(widths == sigma)
            lattice = _Lattice.of(centres[group], theta[group], sigma, reach=reach)
            if lattice is not None:
                self._lattices.append(lattice)
                rest[group] = False
        self._rest = (
            _Neighbourhoods(centres[rest], theta[rest], widths[rest], reach=reach)
            if rest.any()
            else None
        )

    def evaluate(self, points: Array, x: float, y: float) -> Array:
        """``(h, dh/dx, dh/dy)`` ``(3, K)`` at floor points ``points`` ``(2, K)`` (x row, y row),
        all within ``reach`` of ``(x, y)``."""
        out = np.zeros((3, points.shape[1]))
        for lattice in self._lattices:
            lattice.add(points, x, y, out)
        if self._rest is not None:
            out += self._rest.evaluate(points, x, y)
        out[0] += self.bias
        return out

    def point(self, px: float, py: float, x: float, y: float) -> tuple[float, float, float]:
        """``(h, dh/dx, dh/dy)`` at one floor point ``(px, py)`` within ``reach`` of ``(x, y)``:
        :meth:`evaluate`'s numbers for one point, in half its numpy calls (the planar single
        integrator's filter step, :mod:`casl.filter.points`)."""
        h = gx = gy = 0.0
        for lattice in self._lattices:
            part = lattice.point(px, py, x, y)
            if part is not None:
                h, gx, gy = h + part[0], gx + part[1], gy + part[2]
        if self._rest is not None:
            rest = self._rest.evaluate(np.array(((px,), (py,))), x, y)[:, 0].tolist()
            h, gx, gy = h + rest[0], gx + rest[1], gy + rest[2]
        return h + self.bias, gx, gy

    def lattice_parts(self) -> list[tuple[float | int | Array, ...]] | None:
        """Each lattice's numbers for the compiled step (:mod:`casl.filter.compiled`), or
        ``None`` if some centres lie on no lattice (summed directly, in Python only)."""
        if self._rest is not None:
            return None
        return [lattice.parts() for lattice in self._lattices]

    def footprint(self, ahead: Array, rims: Array) -> FootprintPoints:
        """The points ``(x, y) + ahead_k (cos, sin) + rims_k`` laid out for
        :meth:`footprint_rows`."""
        k = len(ahead)
        place = np.zeros((2 * k, 5))
        place[:k, 0] = place[k:, 1] = 1.0
        place[:k, 2] = place[k:, 3] = ahead
        place[:k, 4], place[k:, 4] = rims[:, 0], rims[:, 1]
        maps = [lattice.footprint_map(ahead, rims) for lattice in self._lattices]
        return FootprintPoints(np.ascontiguousarray(ahead), np.ascontiguousarray(rims), place, maps)

    def footprint_rows(
        self, points: FootprintPoints, x: float, y: float, cos: float, sin: float
    ) -> Array:
        """``(K, 3)``: ``(grad h . (cos, sin), ahead_k grad h . (-sin, cos), h - bias)`` at each
        point at state ``(x, y, heading)`` with ``cos``, ``sin`` of the heading."""
        out: Array | None = None
        for lattice, linear in zip(self._lattices, points.maps, strict=True):
            part = lattice.footprint_rows(linear, len(points.ahead), x, y, cos, sin)
            if part is not None:
                out = part if out is None else out + part
        if self._rest is not None:
            xy = (points.place @ np.array((x, y, cos, sin, 1.0))).reshape(2, -1)
            hg = self._rest.evaluate(xy, x, y)
            rows = np.empty((len(points.ahead), 3))
            rows[:, 0] = cos * hg[1] + sin * hg[2]
            rows[:, 1] = (cos * hg[2] - sin * hg[1]) * points.ahead
            rows[:, 2] = hg[0]
            out = rows if out is None else out + rows
        return np.zeros((len(points.ahead), 3)) if out is None else out


class _Lattice:
    """The centres of one width on a square lattice ``x0 + step i``, ``y0 + step j`` (module
    docstring), their weights a dense grid (zero where there is no node), padded with zeros so
    that the window round the chair anywhere near the lattice is a view of it."""

    MAX_NODES = 1_000_000  # a dense grid larger than this (24 MB padded, x3) is summed directly

    def __init__(
        self, origin: tuple[float, float], step: float, grid: Array, sigma: float, reach: float
    ):
        self._x0, self._y0 = origin
        self._step = step
        self._k = -0.5 / sigma**2
        self._inv_s2 = 1.0 / sigma**2
        # The window: columns ix - off .. ix + off round the chair's column ix = floor((x - x0) /
        # step) hold every node within reach + CUTOFF sigma of a point within reach of the chair.
        self._off = math.ceil((reach + CUTOFF * sigma) / step)
        n = self._n = 2 * self._off + 1
        self._local = step * np.arange(n)  # the window's nodes in its own coordinates
        self._local2 = np.ascontiguousarray(np.vstack([self._local, self._local]))  # (2, n)
        # [Theta, x Theta, y Theta] at each node (x, y: the node's floor coordinates), the three
        # side by side for each column j, so the window's (n, 3 n) block is a strided view.
        nx, ny = grid.shape
        padded = np.zeros((nx + 2 * n, ny + 2 * n, 3))
        padded[n : n + nx, n : n + ny, 0] = grid
        xs = self._x0 + step * np.arange(-n, nx + n)
        ys = self._y0 + step * np.arange(-n, ny + n)
        padded[..., 1] = xs[:, None] * padded[..., 0]
        padded[..., 2] = ys[None, :] * padded[..., 0]
        self._padded = padded.reshape(nx + 2 * n, 3 * (ny + 2 * n))
        self._last = (nx + n, ny + n)  # the last window start (padded index) that holds a node

    def parts(self) -> tuple[float | int | Array, ...]:
        """``(x0, y0, step, k, 1 / sigma^2, off, n, last x, last y, rows, cols, padded grid)``:
        what :mod:`casl.filter._step` reads of this lattice."""
        rows, cols = self._padded.shape
        return (
            self._x0,
            self._y0,
            self._step,
            self._k,
            self._inv_s2,
            self._off,
            self._n,
            *self._last,
            rows,
            cols,
            self._padded,
        )

    @classmethod
    def of(cls, centres: Array, theta: Array, sigma: float, *, reach: float) -> _Lattice | None:
        """The lattice through ``centres`` ``(c, 2)``, or ``None`` if they lie on none (to within
        ``1e-9`` steps, so that ``h`` moves by less than about ``1e-9 |theta|``)."""
        lo = centres.min(axis=0)
        span = centres.max(axis=0) - lo
        gaps = [
            float(np.min(np.diff(u)))
            for u in (np.unique(centres[:, 0]), np.unique(centres[:, 1]))
            if len(u) > 1
        ]
        step = min(gaps) if gaps else sigma
        if not (math.isfinite(step) and step > 1e-6 * sigma):
            return None
        counts = np.round(span / step)
        if counts.max() > 0:  # the step that spans the lattice exactly
            step = float(np.max(span / np.maximum(counts, 1)))
        index = (centres - lo) / step
        nodes = np.round(index)
        shape = nodes.max(axis=0).astype(int) + 1
        if (
            np.max(np.abs(index - nodes)) > 1e-9
            or int(shape[0]) * int(shape[1]) > cls.MAX_NODES
            or len(np.unique(nodes, axis=0)) != len(centres)
        ):
            return None
        grid = np.zeros((int(shape[0]), int(shape[1])))
        ij = nodes.astype(int)
        grid[ij[:, 0], ij[:, 1]] = theta
        return cls((float(lo[0]), float(lo[1])), step, grid, sigma, reach)

    def _window(self, x: float, y: float) -> tuple[float, float, Array] | None:
        """The window round ``(x, y)``: its origin (its first node) and its ``(n, 3 n)`` block of
        ``[Theta, x Theta, y Theta]``; ``None`` where it holds no node."""
        i = int((x - self._x0) // self._step) - self._off  # the window's first column
        j = int((y - self._y0) // self._step) - self._off
        n = self._n
        if not (-n < i < self._last[0] - n and -n < j < self._last[1] - n):
            return None
        return (
            self._x0 + self._step * i,
            self._y0 + self._step * j,
            self._padded[i + n : i + 2 * n, 3 * (j + n) : 3 * (j + 2 * n)],
        )

    def add(self, points: Array, x: float, y: float, out: Array) -> None:
        """Add this lattice's ``(h - bias, dh/dx, dh/dy)`` at ``points`` ``(2, K)`` near ``(x,
        y)`` to ``out`` ``(3, K)``."""
        window = self._window(x, y)
        if window is None:
            return
        x0, y0, theta3 = window
        k, n = points.shape[1], self._n
        q = points - np.array([[x0], [y0]])  # window coordinates
        e = self._local - q.reshape(2 * k, 1)  # (2K, n): s i - q
        np.multiply(e, e, out=e)
        e *= self._k
        np.exp(e, out=e)
        f = e[k:, None, :] @ (e[:k] @ theta3).reshape(k, n, 3)  # (K, 1, 3): h, t_x, t_y
        h = f[:, 0, 0]
        out[0] += h
        out[1:] += (f[:, 0, 1:].T - points * h) * self._inv_s2

    def point(self, px: float, py: float, x: float, y: float) -> tuple[float, float, float] | None:
        """:meth:`add` for one point ``(px, py)``: ``(h - bias, dh/dx, dh/dy)``, the same
        operations on vectors instead of ``(1, n)`` blocks; ``None`` where no node is near."""
        window = self._window(x, y)
        if window is None:
            return None
        x0, y0, theta3 = window
        e = self._local2 - np.array(((px - x0,), (py - y0,)))  # (2, n): s i - q
        e *= e
        e *= self._k
        np.exp(e, out=e)
        h, tx, ty = (e[1] @ (e[0] @ theta3).reshape(self._n, 3)).tolist()
        g = self._inv_s2
        return h, (tx - px * h) * g, (ty - py * h) * g

    def footprint_map(self, ahead: Array, rims: Array) -> Array:
        """The linear map ``(15, 2 K n + 9 K)`` from ``w`` (:meth:`footprint_rows`) to the
        exponents ``k (s i - q)^2`` of the points' ``e_x`` ``(K, n)``, then their ``e_y``, then
        each point's ``(3, 3)`` coefficients taking ``(h, t_x, t_y)`` to its row.

        In the window's coordinates (its first node at 0, node ``i`` at ``s i``), with ``q_x = a +
        l cos + r_x`` (``a``: the state's x there) and ``m = s i - r_x``: ``(s i - q_x)^2 = m^2 - 2
        m a - 2 m l cos + a^2 + 2 l a cos + l^2 cos^2``. With ``t_x = e_x' X Theta e_y`` (and
        ``t_y``) in floor coordinates, ``grad h . (cos, sin) = (cos t_x + sin t_y - h (p_x cos +
        p_y sin)) / sigma^2`` and ``p_x cos + p_y sin = x cos + y sin + l + r_x cos + r_y sin``;
        ``grad h . (-sin, cos)`` likewise with ``p_y cos - p_x sin = y cos - x sin + r_y cos - r_x
        sin``."""
        k, n, kk, g = len(ahead), self._n, self._k, self._inv_s2
        out = np.zeros((2 * k * n + 9 * k, 15))
        exps = out[: 2 * k * n].reshape(2, k, n, 15)
        # w = (1, a, cos, a^2, a cos, cos^2, b, sin, b^2, b sin, sin^2, x cos, y sin, y cos, x sin)
        for axis, (base, trig, square, cross, trig2) in enumerate(
            ((1, 2, 3, 4, 5), (6, 7, 8, 9, 10))
        ):
            for p in range(k):
                m = self._local - rims[p, axis]
                row = exps[axis, p]
                row[:, 0] = kk * m * m
                row[:, base] = -2.0 * kk * m
                row[:, trig] = -2.0 * kk * m * ahead[p]
                row[:, square] = kk
                row[:, cross] = 2.0 * kk * ahead[p]
                row[:, trig2] = kk * ahead[p] ** 2
        coef = out[2 * k * n :].reshape(k, 3, 3, 15)  # point, row (c0, c1, h), (h, t_x, t_y)
        for p in range(k):
            ell, rx, ry = float(ahead[p]), float(rims[p, 0]), float(rims[p, 1])
            coef[p, 0, 0, [0, 11, 12, 2, 7]] = [-g * ell, -g, -g, -g * rx, -g * ry]
            coef[p, 0, 1, 2] = coef[p, 0, 2, 7] = g
            gl = g * ell
            coef[p, 1, 0, [13, 14, 2, 7]] = [-gl, gl, -gl * ry, gl * rx]
            coef[p, 1, 1, 7] = -gl
            coef[p, 1, 2, 2] = gl
            coef[p, 2, 0, 0] = 1.0
        return np.ascontiguousarray(out.T)

    def footprint_rows(
        self, linear: Array, k: int, x: float, y: float, cos: float, sin: float
    ) -> Array | None:
        """This lattice's part of :meth:`LocalKernel.footprint_rows` ``(K, 3)``; ``None`` where
        no node is near. Six numpy calls: ``w``, the map, the exponentials, two products, the
        rows."""
        window = self._window(x, y)
        if window is None:
            return None
        x0, y0, theta3 = window
        a, b = x - x0, y - y0
        w = np.array(
            (
                1.0,
                a,
                cos,
                a * a,
                a * cos,
                cos * cos,
                b,
                sin,
                b * b,
                b * sin,
                sin * sin,
                x * cos,
                y * sin,
                y * cos,
                x * sin,
            )
        )
        z = w @ linear
        n = self._n
        e = z[: 2 * k * n]
        np.exp(e, out=e)
        f = e[k * n :].reshape(k, 1, n) @ (e[: k * n].reshape(k, n) @ theta3).reshape(k, n, 3)
        return (z[2 * k * n :].reshape(k, 3, 3) @ f.reshape(k, 3, 1)).reshape(k, 3)


class _Neighbourhoods:
    """The centres that matter round each cell of a grid over them, precomputed: those within
    ``reach + CUTOFF sigma_i`` of the chair's cell are summed directly; outside the grid, all."""

    CELL = 0.5  # [m] or the data's units: cells are at least one main width

    def __init__(self, centres: Array, theta: Array, widths: Array, *, reach: float):
        k = -0.5 / widths**2
        tw = theta / widths**2
        self._all = self._pack(
            centres, k, np.vstack([theta, tw, tw * centres[:, 0], tw * centres[:, 1]])
        )
        self._cell = max(self.CELL, float(widths.max()))
        self._lo = centres.min(axis=0) - reach - CUTOFF * widths.max()
        hi = centres.max(axis=0) + reach + CUTOFF * widths.max()
        self._shape = tuple(np.ceil((hi - self._lo) / self._cell).astype(int).tolist())
        mid = self._lo + self._cell * (np.indices(self._shape).reshape(2, -1).T + 0.5)  # (cells, 2)
        limit = reach + CUTOFF * widths + self._cell / math.sqrt(2)  # (c,)
        d2 = ((mid[:, None, :] - centres[None]) ** 2).sum(axis=2)  # (cells, c): built once
        near = d2 <= limit[None, :] ** 2
        self._tables = [self._pack(centres[m], k[m], self._all[1][:, m]) for m in near]

    @staticmethod
    def _pack(centres: Array, k: Array, moments: Array) -> tuple[Array, Array]:
        exponents = np.column_stack(
            [-2.0 * k[:, None] * centres, k * np.einsum("ij,ij->i", centres, centres), k]
        )
        return np.ascontiguousarray(exponents), np.ascontiguousarray(moments)

    def _around(self, x: float, y: float) -> tuple[Array, Array]:
        i = int((x - self._lo[0]) // self._cell)
        j = int((y - self._lo[1]) // self._cell)
        if 0 <= i < self._shape[0] and 0 <= j < self._shape[1]:
            return self._tables[i * self._shape[1] + j]
        return self._all

    def evaluate(self, points: Array, x: float, y: float) -> Array:
        """``(h - bias, dh/dx, dh/dy)`` ``(3, K)`` at ``points`` ``(2, K)`` near ``(x, y)``.

        With ``k_i = -1 / (2 sigma_i^2)``: ``w_ik = theta_i exp(k_i |c_i - p_k|^2)`` and ``k_i
        |c_i - p|^2 = -2 k_i c_i . p + k_i |c_i|^2 + k_i |p|^2``, so the product of the centres'
        ``(-2 k_i c_i, k_i |c_i|^2, k_i)`` with ``(p, 1, |p|^2)`` gives every exponent; one more
        gives ``(sum w, sum w / sigma^2, sum w c / sigma^2)``, and ``grad h = sum w (c - p) /
        sigma^2``."""
        exponents, moments = self._around(x, y)
        lifted = np.empty((4, points.shape[1]))
        lifted[:2] = points
        lifted[2] = 1.0
        lifted[3] = np.einsum("ij,ij->j", points, points)
        arg = exponents @ lifted  # (c, K)
        np.exp(arg, out=arg)
        s = moments @ arg  # (4, K)
        out = np.empty((3, points.shape[1]))
        out[0] = s[0]
        np.subtract(s[2:], s[1] * points, out=out[1:])
        return out


__all__ = ["CUTOFF", "FootprintPoints", "LocalKernel"]
