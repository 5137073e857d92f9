"""The real-time control-barrier safety filter on a learned ``h``: the assist.

For a state ``x`` and the user's command ``u_nominal`` the filter returns

    u = argmin |u - u_nominal|_W^2
        subject to  grad h(p_k) . (a_k(x) + B_k(x) u) + alpha (h(p_k) - level) >= 0   for every k,
                    u_min <= u <= u_max

with ``p_k`` the model's barrier points at ``x`` (:attr:`casl.SafetyModel.body`: the rim of the
wheelchair's footprint for a ``casl.model/v2`` fit, one look-ahead point for a ``v1`` model) and
``pdot_k = a_k + B_k u`` from :meth:`casl.ControlAffine.body_rates`. For the unicycle both ``v``
and ``omega`` move every rim point, so the filter can brake *and* steer. ``W = diag(weights)``.
The kept set is ``{h >= level}`` at every barrier point, so the whole chair stays in it.

:class:`FilterConfig` holds the assist's settings; its defaults are the measured best (the
reasons in ``docs/worlds.md``), and ``SafetyFilter(model)`` with no other argument is exactly
the assist the app uses and ``casl evaluate`` reports.

Each row is a half-plane ``c_k . u >= d_k`` (``c_k = B_k' grad h``, ``d_k = alpha (level - h_k) -
grad h . a_k``). Rows that every input of the box satisfies are dropped first (most, far from
the boundary). Then, exactly and without a solver:

* **no row left, or the clipped nominal meets them all**: it comes back (``active`` False; an
  in-box nominal comes back bit for bit);
* **one row**: the KKT conditions give ``u(lam) = clip(u_nominal + lam W^-1 c)`` with ``lam >=
  0``; ``phi(lam) = c . u(lam)`` is piecewise linear and non-decreasing with at most ``2 m``
  breakpoints, so walk them to the crossing of ``d`` and interpolate;
* **several rows** (two inputs): in the coordinates ``z = W^(1/2) u`` the problem is the
  projection of ``z_nominal`` onto a convex polygon, which lies on an edge (the projection onto
  one line) or at a vertex (where two lines cross). Rows enter one at a time, the most violated
  first; the nearest candidate of the rows so far is the optimum of a relaxation, so the first
  one that meets every row is the solution (one or two rows, mostly: neighbouring rim points
  give nearly the same row);
* **no bounded input meets every row** (``feasible`` False): the filter returns the input of the
  box whose worst row falls shortest in ``h``'s own unit (for one row, the box corner maximising
  ``c . u``; with several, the best of the candidates of the rows that proved it infeasible, the
  box's corners and its slowest inputs, each scored on every row, the slowest of those within a
  thousandth of the best), with the remaining ``violation``. Inputs with
  ``c_i = 0`` in a one-row problem are set to the bounded value nearest zero (a filter that cannot
  tell which way is safe stops rather than carrying on). The nominal input is never passed
  through silently.

``filter(x, u_nominal, u_min=..., u_max=...)`` narrows the box for one call, e.g. to what the
wheelchair's acceleration limits allow this step (:meth:`casl.Simulator.input_bounds`).

A step takes tens of microseconds, and on arrays this small a numpy call's fixed cost (about a
microsecond) outweighs its arithmetic: ``h`` and ``grad h`` at the points come from a handful of
calls (:mod:`casl.local_kernel`), and the rows are then solved as Python floats (an operation
~30 ns), first checking whether the clipped nominal already meets them all.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from casl.barrier import BarrierPoints
from casl.dynamics import ControlAffine, Unicycle
from casl.errors import InvalidConfig
from casl.filter.config import FilterConfig
from casl.kernel import Array
from casl.local_kernel import FootprintPoints, LocalKernel
from casl.model import SafetyModel


@dataclass(frozen=True)
class FilterProblem:
    """One step's QP in numbers: min |u - u_nominal|_W^2 s.t. ``C u >= d``, ``u_min <= u <= u_max``."""

    c: Array  # (K, m) one row per barrier point
    d: Array  # (K,)
    u_min: Array  # (m,)
    u_max: Array  # (m,)
    u_nominal: Array  # (m,)
    weights: Array  # (m,)
    h: float  # least h over the barrier points


@dataclass(frozen=True)
class FilterResult:
    """The filtered input and what the filter did."""

    u: Array  # (m,) input to apply
    u_nominal: Array  # (m,) the command it started from
    h: float  # least h over the barrier points
    active: bool  # the barrier constraints changed the (box-clipped) command
    feasible: bool  # some bounded input meets every constraint; False: u violates them least
    violation: float  # max_k max(0, d_k - c_k . u): how far u falls short


class SafetyFilter:
    """The assist: ``u = argmin |u - u_nominal|_W^2`` s.t. the barrier condition at every barrier
    point and the input box (module docstring).

    ``SafetyFilter(model)`` builds it from the model's own dynamics and :class:`FilterConfig`'s
    defaults. ``dynamics``: the robot's dynamics (must match the model's, parameters included);
    ``config``: the settings; ``alpha``, ``level``, ``weights`` (per-input cost weights, e.g.
    ``(1, 0.02)``), ``u_min``/``u_max`` (the input box, default the dynamics'): overrides.
    """

    def __init__(
        self,
        model: SafetyModel,
        dynamics: ControlAffine | None = None,
        *,
        config: FilterConfig | None = None,
        alpha: float | None = None,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        level: float | None = None,
        weights: ArrayLike | None = None,
    ):
        dynamics = dynamics if dynamics is not None else model.dynamics_model()
        _check_match(model, dynamics)
        cfg = config or FilterConfig()
        alpha = cfg.alpha if alpha is None else alpha
        level = cfg.level if level is None else level
        if not (math.isfinite(alpha) and alpha > 0):
            raise InvalidConfig(f"alpha must be a positive number, got {alpha}")
        if not math.isfinite(level):
            raise InvalidConfig(f"level must be a finite number, got {level}")
        m = dynamics.control_dim
        self.model = model
        self.dynamics = dynamics
        self.config = cfg
        self.alpha = float(alpha)
        self.level = float(level)
        self.u_min = (
            dynamics.u_min.copy() if u_min is None else np.asarray(u_min, dtype=float).reshape(m)
        )
        self.u_max = (
            dynamics.u_max.copy() if u_max is None else np.asarray(u_max, dtype=float).reshape(m)
        )
        if np.any(self.u_min > self.u_max):
            raise InvalidConfig("u_min must not exceed u_max")
        self.weights = np.asarray(
            cfg.weights(dynamics) if weights is None else weights, dtype=float
        ).reshape(m)
        if not np.all(self.weights > 0):
            raise InvalidConfig("weights must be positive")
        if len(model.points) > 1 and m != 2:
            raise InvalidConfig("several barrier points need a two-input robot")
        self._inverse_weights = (1.0 / self.weights).tolist()
        self._sqrt_w = np.sqrt(self.weights)
        self._w2 = (self._sqrt_w * self._sqrt_w).tolist()
        self._u_shape = (m,)
        self._box_lists = self.u_min.tolist(), self.u_max.tolist()
        self._anchors = np.ascontiguousarray(model.points.anchors)
        self._rims = np.ascontiguousarray(model.points.rims)
        self._bias = float(model.bias)
        self._alpha_level = self.alpha * self.level
        reach = float(np.max(np.hypot(*self._anchors.T) + np.hypot(*self._rims.T)))
        self._kernel = LocalKernel(model, reach=reach)
        self._sectors = (
            _HeadingSectors(model.points, self._kernel) if isinstance(dynamics, Unicycle) else None
        )

    def build(
        self,
        x: ArrayLike,
        u_nominal: ArrayLike,
        *,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
    ) -> FilterProblem:
        """The QP of one step at state ``x`` ``(n,)`` for ``u_nominal`` ``(m,)``."""
        c, d, h = self._constraints(x)
        lo, hi = self._box(u_min, u_max)
        return FilterProblem(
            c=c,
            d=d,
            u_min=np.array(lo),
            u_max=np.array(hi),
            u_nominal=np.asarray(u_nominal, dtype=float).reshape(self.dynamics.control_dim),
            weights=self.weights,
            h=h,
        )

    def filter(
        self,
        x: ArrayLike,
        u_nominal: ArrayLike,
        *,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
    ) -> FilterResult:
        """The safe input closest to ``u_nominal`` at state ``x`` (see the module docstring)."""
        lo, hi = self._box(u_min, u_max)
        nominal = np.asarray(u_nominal, dtype=float)
        if nominal.shape != self._u_shape:
            nominal = nominal.reshape(self._u_shape)
        if self._sectors is not None:  # the hot path: rows as Python floats, solved as such
            u, violation, active, feasible, h = self._footprint_step(x, lo, hi, nominal.tolist())
        else:
            c, d, h = self._constraints(x)
            u, violation, active, feasible = _solve_rows(
                c, d, np.array(lo), np.array(hi), nominal, self._inverse_weights, self._sqrt_w
            )
        return FilterResult(np.array(u), nominal, h, active, feasible, violation)

    def barrier_condition(self, x: ArrayLike, u: ArrayLike) -> float:
        """``min_k grad h(p_k) . (a_k + B_k u) + alpha (h(p_k) - level)``: ``>= 0`` when ``u`` is
        safe at ``x``."""
        c, d, _ = self._constraints(x)
        return float(np.min(c @ np.asarray(u, dtype=float).reshape(self._u_shape) - d))

    def _box(
        self, u_min: ArrayLike | None, u_max: ArrayLike | None
    ) -> tuple[list[float], list[float]]:
        """The filter's box narrowed to ``[u_min, u_max]`` for one call, as Python floats."""
        lo, hi = self._box_lists
        if u_min is None and u_max is None:
            return lo, hi
        if u_min is not None:
            lo = [a if a > b else b for a, b in zip(lo, self._bound(u_min), strict=True)]
        if u_max is not None:
            hi = [a if a < b else b for a, b in zip(hi, self._bound(u_max), strict=True)]
        if not all([a <= b for a, b in zip(lo, hi, strict=True)]):
            raise InvalidConfig(f"empty input box: u_min {lo} exceeds u_max {hi}")
        return lo, hi

    def _bound(self, value: ArrayLike) -> list[float]:
        """One bound as ``m`` Python floats (a scalar is every input's)."""
        if type(value) is np.ndarray and value.shape == self._u_shape and value.dtype == float:
            return value.tolist()
        v = np.asarray(value, dtype=float)
        if v.shape == self._u_shape:
            return v.tolist()
        if v.shape == ():
            return [float(v)] * self._u_shape[0]
        raise InvalidConfig(f"u_min and u_max must have {self._u_shape[0]} entries")

    def _footprint_table(self, x: ArrayLike) -> tuple[list[list[float]], list[bool]]:
        """``(grad h . (cos, sin), l_k grad h . (-sin, cos), h - bias)`` at each barrier point in
        use at the unicycle's state ``x`` (in closed form: ``a = 0``, ``B_k = [[cos, -l_k sin],
        [sin, l_k cos]]``, so these are ``c_k``), and which of the points are rear points."""
        if type(x) is np.ndarray and x.shape == (3,):
            px, py, th = x.tolist()
        else:
            px, py, th = np.asarray(x, dtype=float).reshape(3).tolist()
        assert self._sectors is not None
        sector = self._sectors.at(th)
        rows = self._kernel.footprint_rows(sector.points, px, py, math.cos(th), math.sin(th))
        return rows.tolist(), sector.rear_list

    def _footprint_rows(self, x: ArrayLike) -> tuple[list[tuple[float, float, float]], float]:
        """The unicycle's rows ``(c_k0, c_k1, d_k)`` of ``C u >= d`` at state ``x`` as Python
        floats, and the least ``h`` over the barrier points in use."""
        table, rear_list = self._footprint_table(x)
        bias, alpha, alpha_level = self._bias, self.alpha, self._alpha_level
        rows = []
        low = math.inf
        for (c0, c1, h), rear in zip(table, rear_list, strict=True):
            h += bias
            if h < low:
                low = h
            if rear and not c0 > 0.0:  # a rear point guards reversing only (module docstring)
                continue
            rows.append((c0, c1, alpha_level - alpha * h))
        return rows, low

    def _footprint_step(
        self, x: ArrayLike, lo: list[float], hi: list[float], un: list[float]
    ) -> tuple[list[float], float, bool, bool, float]:
        """:meth:`_footprint_rows` and :func:`_solve_two` in one pass over the rows: each row is
        made, kept only if some box input violates it, and checked at the clipped nominal."""
        table, rear_list = self._footprint_table(x)
        bias, alpha, alpha_level = self._bias, self.alpha, self._alpha_level
        (l0, l1), (h0, h1), (n0, n1) = lo, hi, un
        u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
        u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
        binding = []
        low = math.inf
        meets = True
        for (c0, c1, h), rear in zip(table, rear_list, strict=True):
            h += bias
            if h < low:
                low = h
            if rear and not c0 > 0.0:  # as in _footprint_rows
                continue
            d = alpha_level - alpha * h
            if (c0 * l0 if c0 >= 0 else c0 * h0) + (c1 * l1 if c1 >= 0 else c1 * h1) < d:
                binding.append((c0, c1, d))
                if meets and c0 * u0 + c1 * u1 - d < 0.0:
                    meets = False
        if meets:  # rows that no box input violates are met at the clipped nominal too
            return [u0, u1], 0.0, False, True, low
        if len(binding) == 1:
            a0, a1, di = binding[0]
            u, g, active, feasible = _solve2([a0, a1], di, lo, hi, un, self._inverse_weights)
            return u, max(0.0, di - g), active, feasible, low
        return (*_solve_polygon(binding, lo, hi, un, self._w2), low)

    def _constraints(self, x: ArrayLike) -> tuple[Array, Array, float]:
        """``(C (K, m), d (K,), least h)`` of the half-planes ``C u >= d`` at state ``x``."""
        if self._sectors is not None:
            rows, low = self._footprint_rows(x)
            table = np.array(rows, dtype=float).reshape(-1, 3)
            return table[:, :2].copy(), table[:, 2].copy(), low
        x = np.asarray(x, dtype=float)
        points = self.dynamics.body_points(x, self._anchors) + self._rims
        a, b = self.dynamics.body_rates(x, self._anchors)
        hg = self._kernel.evaluate(np.ascontiguousarray(points.T), float(x[0]), float(x[1]))
        h, g = hg[0], hg[1:].T
        c = np.einsum("kp,kpm->km", g, b)
        return c, self.alpha * (self.level - h) - np.einsum("kp,kp->k", g, a), float(h.min())

    def feasible(self, x: ArrayLike) -> bool:
        """Whether some input of the box meets every row of the barrier condition at state ``x``
        (what :func:`casl.verify` certifies over whole cells)."""
        c, d, _ = self._constraints(x)
        zero = np.minimum(np.maximum(0.0, self.u_min), self.u_max)
        *_, ok = _solve_rows(
            c, d, self.u_min, self.u_max, zero, self._inverse_weights, self._sqrt_w
        )
        return ok


class _HeadingSectors:
    """The unicycle's barrier points as rim offsets and look-ahead distances, for each heading.

    A point with ``rear`` set is used only while its rim lies behind the heading (``rim . (cos,
    sin) < 0``). That set changes only where the heading crosses a rim's angle plus or minus a
    right angle, so one table per interval between those angles is built once and looked up with
    a bisection at each step (on a crossing itself, the interval after it)."""

    def __init__(self, points: BarrierPoints, kernel: LocalKernel):
        if np.any(points.anchors[:, 1] != 0):
            raise InvalidConfig(
                "the unicycle's barrier anchors must lie on its axis (forward only)"
            )
        self._rims, self._ahead, self._rear = points.rims, points.anchors[:, 0], points.rear_flags
        angle = np.arctan2(self._rims[self._rear, 1], self._rims[self._rear, 0])
        cuts = np.unique(
            np.round(np.concatenate([angle + np.pi / 2, angle - np.pi / 2]) % (2 * np.pi), 12)
        )
        self._cuts = cuts.tolist()
        edges = [*self._cuts, (self._cuts[0] if self._cuts else 0.0) + 2 * np.pi]
        starts = [edges[-1] - 2 * np.pi, *self._cuts]  # interval i runs from starts[i] to edges[i]
        self._tables = [
            self._table(0.5 * (lo + hi), kernel) for lo, hi in zip(starts, edges, strict=True)
        ]

    def _table(self, th: float, kernel: LocalKernel) -> _Sector:
        use = ~self._rear | (self._rims @ (math.cos(th), math.sin(th)) < 0.0)
        return _Sector(
            kernel.footprint(self._ahead[use], self._rims[use]), self._rear[use].tolist()
        )

    def at(self, th: float) -> _Sector:
        """The points in use at heading ``th``."""
        return self._tables[bisect.bisect_right(self._cuts, th % (2 * math.pi)) % len(self._tables)]


@dataclass(frozen=True, eq=False)
class _Sector:
    """The barrier points in use over one interval of headings, laid out for the kernel
    (:meth:`casl.local_kernel.LocalKernel.footprint_rows`), and which of them are rear points."""

    points: FootprintPoints
    rear_list: list[bool]


def _check_match(model: SafetyModel, dynamics: ControlAffine) -> None:
    """A model learned for other dynamics, another look-ahead or footprint is refused: its ``h``
    would be read at the wrong points."""
    if dynamics.name != model.dynamics:
        raise InvalidConfig(
            f"the model was learned for {model.dynamics!r} dynamics, not {dynamics.name!r}"
        )
    if not isinstance(dynamics, Unicycle):
        return
    ahead = float(np.max(model.points.anchors[:, 0]))
    if not math.isclose(ahead, dynamics.lookahead, rel_tol=1e-6):
        raise InvalidConfig(
            f"the model's h lives on a look-ahead point {ahead:g} m ahead; the dynamics use {dynamics.lookahead:g} m"
        )
    if model.input == "footprint" and not math.isclose(
        model.points.radius, dynamics.radius, rel_tol=1e-6
    ):
        raise InvalidConfig(
            f"the model keeps h >= 0 on a footprint of radius {model.points.radius:g} m; this chair's "
            f"footprint is {dynamics.radius:g} m"
        )


def solve(problem: FilterProblem) -> FilterResult:
    """Exact solution of one :class:`FilterProblem` (see the module docstring)."""
    u, violation, active, feasible = _solve_rows(
        problem.c,
        problem.d,
        problem.u_min,
        problem.u_max,
        problem.u_nominal,
        (1.0 / problem.weights).tolist(),
        np.sqrt(problem.weights),
    )
    return FilterResult(np.array(u), problem.u_nominal, problem.h, active, feasible, violation)


def _solve_rows(
    c: Array, d: Array, lo: Array, hi: Array, un: Array, inv_w: list[float], sqrt_w: Array
) -> tuple[list[float], float, bool, bool]:
    """``(u, violation, active, feasible)`` for min |u - un|_W^2 s.t. ``c u >= d`` and the box."""
    if c.shape[1] == 2:
        rows = list(zip(c[:, 0].tolist(), c[:, 1].tolist(), d.tolist(), strict=True))
        w2 = (sqrt_w * sqrt_w).tolist()
        return _solve_two(rows, lo.tolist(), hi.tolist(), un.tolist(), inv_w, w2)
    worst_case = np.minimum(c * lo, c * hi).sum(axis=1)
    rows_in = np.flatnonzero(worst_case < d)  # rows some box input violates; others never bind
    if len(rows_in) == 0:
        return np.minimum(np.maximum(un, lo), hi).tolist(), 0.0, False, True
    if len(rows_in) > 1:
        raise InvalidConfig("several rows need a two-input robot")
    i = int(rows_in[0])  # one barrier point: one row
    ci, di = c[i].tolist(), float(d[i])
    u, g, active, feasible = _solve(ci, di, lo.tolist(), hi.tolist(), un.tolist(), inv_w)
    return u, max(0.0, di - g), active, feasible


def _solve_two(
    rows: list[tuple[float, float, float]],
    lo: list[float],
    hi: list[float],
    un: list[float],
    inv_w: list[float],
    w2: list[float],
) -> tuple[list[float], float, bool, bool]:
    """:func:`_solve_rows` for two inputs on rows ``(c_k0, c_k1, d_k)`` as Python floats (on so
    few numbers a float operation costs ~30 ns, a numpy call ~1 us)."""
    (l0, l1), (h0, h1), (n0, n1) = lo, hi, un
    u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
    u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
    if all(a0 * u0 + a1 * u1 - di >= 0.0 for a0, a1, di in rows):
        return [u0, u1], 0.0, False, True  # the (clipped) nominal meets every row: most steps
    # rows some box input violates (the least of c . u over the box is below d); others never bind
    rows = [
        r
        for r in rows
        if (r[0] * l0 if r[0] >= 0 else r[0] * h0) + (r[1] * l1 if r[1] >= 0 else r[1] * h1) < r[2]
    ]
    if not rows:
        return [u0, u1], 0.0, False, True
    if len(rows) == 1:
        a0, a1, di = rows[0]
        u, g, active, feasible = _solve2([a0, a1], di, lo, hi, un, inv_w)
        return u, max(0.0, di - g), active, feasible
    return _solve_polygon(rows, lo, hi, un, w2)


def _solve_polygon(
    rows: list[tuple[float, float, float]],
    lo: list[float],
    hi: list[float],
    un: list[float],
    w2: list[float],
) -> tuple[list[float], float, bool, bool]:
    """Two inputs, several rows that bind (module docstring).

    Rows are added one at a time, the most violated first: the optimum over a subset of the rows
    is the optimum of a relaxation, so once it meets every row it is the solution (usually after
    one or two rows, as neighbouring barrier points give nearly the same row). Each subset is
    solved exactly by :func:`_best_candidate`."""
    box = lo, hi
    (l0, l1), (h0, h1) = box
    n0, n1 = un
    w0, w1 = w2
    inv_w = [1.0 / w0, 1.0 / w1]
    tol = 1e-9 * (1.0 + max(abs(r[2]) for r in rows))
    u0 = min(max(n0, l0), h0)
    u1 = min(max(n1, l1), h1)
    work: list[tuple[float, float, float]] = []
    # The candidates of ``work`` (:func:`_candidates`), kept as rows enter: (order, u0, u1) with
    # ``order`` their place in :func:`_candidates`'s list, and which of them meet all of ``work``.
    found: list[tuple[tuple[int, int, int], float, float]] = []
    meeting: list[tuple[float, tuple[int, int, int], float, float]] = []  # (cost, order, u0, u1)
    best: tuple[float, float] | None = (u0, u1)
    while best is not None:
        v0, v1 = best
        slacks = [a0 * v0 + a1 * v1 - di for a0, a1, di in rows]
        slack = min(slacks)
        if slack >= -tol:
            return list(best), max(0.0, -slack), bool(work), True
        row = rows[slacks.index(slack)]  # the most violated, the first on a tie
        if row in work:  # rounding: the subset's optimum misses its own row
            best = _best_candidate(rows, box, (n0, n1), (w0, w1), tol)
            if best is not None:
                return list(best), max(0.0, -_worst(rows, best)), True, True
            break
        a0, a1, di = row
        k = len(work)
        new: list[tuple[tuple[int, int, int], float, float]] = []
        (c0, c1), _, _, ok = _solve2([a0, a1], di, lo, hi, un, inv_w)
        if ok:
            new.append(((0, k, 0), c0, c1))
        for j, (b0, b1, dj) in enumerate(work):  # the crossing of rows j and k, as _candidates
            det = b0 * a1 - b1 * a0
            if abs(det) > 1e-12:
                c0, c1 = (dj * a1 - di * b1) / det, (b0 * di - a0 * dj) / det
                if l0 - 1e-9 <= c0 <= h0 + 1e-9 and l1 - 1e-9 <= c1 <= h1 + 1e-9:
                    new.append(((1, j, k), min(max(c0, l0), h0), min(max(c1, l1), h1)))
        meeting = [m for m in meeting if a0 * m[2] + a1 * m[3] - di >= -tol]
        work.append(row)
        for order, c0, c1 in new:
            if all(b0 * c0 + b1 * c1 - dj >= -tol for b0, b1, dj in work):
                cost = w0 * (c0 - n0) ** 2 + w1 * (c1 - n1) ** 2
                meeting.append((cost, order, c0, c1))
        found += new
        # the exact optimum over ``work`` and the box (:func:`_best_candidate`): the cheapest
        # candidate meeting every row of ``work``, the first in _candidates's order on a tie
        best = min(meeting)[2:] if meeting else None
    # No bounded input meets the rows in ``work``, so none meets them all.
    found.sort()
    return _least_violating(rows, [(c0, c1) for _, c0, c1 in found], box)


def _candidates(
    rows: list[tuple[float, float, float]],
    box: tuple[list[float], list[float]],
    un: tuple[float, float],
    w: tuple[float, float],
) -> list[tuple[float, float]]:
    """Each row's optimum with the box (:func:`_solve2`), and the crossings of two rows' lines
    inside the box: the optimum of a problem over ``rows`` has one or two rows active, so it is
    one of these."""
    (l0, l1), (h0, h1) = box
    inv_w = [1.0 / w[0], 1.0 / w[1]]
    tol = 1e-9
    out = []
    for a0, a1, di in rows:
        (u0, u1), _, _, ok = _solve2([a0, a1], di, [l0, l1], [h0, h1], list(un), inv_w)
        if ok:
            out.append((u0, u1))
    for i in range(len(rows)):
        a0, a1, di = rows[i]
        for b0, b1, dj in rows[i + 1 :]:
            det = a0 * b1 - a1 * b0
            if abs(det) > 1e-12:
                u0, u1 = (di * b1 - dj * a1) / det, (a0 * dj - b0 * di) / det
                if l0 - tol <= u0 <= h0 + tol and l1 - tol <= u1 <= h1 + tol:
                    out.append((min(max(u0, l0), h0), min(max(u1, l1), h1)))
    return out


def _best_candidate(
    rows: list[tuple[float, float, float]],
    box: tuple[list[float], list[float]],
    un: tuple[float, float],
    w: tuple[float, float],
    tol: float,
) -> tuple[float, float] | None:
    """The exact optimum over ``rows`` and the box: the cheapest candidate meeting every row;
    ``None`` if no bounded input does."""
    best, best_cost = None, math.inf
    for u0, u1 in _candidates(rows, box, un, w):
        if _worst(rows, (u0, u1)) >= -tol:
            cost = w[0] * (u0 - un[0]) ** 2 + w[1] * (u1 - un[1]) ** 2
            if cost < best_cost:
                best, best_cost = (u0, u1), cost
    return best


def _worst(rows: list[tuple[float, float, float]], u: tuple[float, float]) -> float:
    """The least ``c . u - d`` over ``rows``."""
    return min(a0 * u[0] + a1 * u[1] - di for a0, a1, di in rows)


def _least_violating(
    rows: list[tuple[float, float, float]],
    candidates: list[tuple[float, float]],
    box: tuple[list[float], list[float]],
) -> tuple[list[float], float, bool, bool]:
    """No bounded input meets every row: of ``candidates`` (those of the rows that showed it),
    the box's corners and its slowest inputs, the one whose worst row falls shortest, ``max_u
    min_k c_k . u - d_k`` in the rows' own unit (how much faster ``h`` falls than allowed); of
    those within a thousandth of it, the slowest. Scaled by each row's norm instead, a row where
    ``h`` is almost flat (floor no run covered) outweighed every other and sent the chair at full
    speed along its gradient, into something a metre or more away; the slowest of near-equals
    stops a chair that cannot tell which way is safe, as one row does (:func:`_solve2`)."""
    (l0, l1), (h0, h1) = box
    still0 = l0 if l0 > 0 else h0 if h0 < 0 else 0.0
    still1 = l1 if l1 > 0 else h1 if h1 < 0 else 0.0
    pool = [
        *candidates,
        (l0, l1),
        (l0, h1),
        (h0, l1),
        (h0, h1),
        (still0, still1),
        (still0, l1),
        (still0, h1),
    ]
    scores = [_worst(rows, u) for u in pool]
    top = max(scores)
    near = [
        u for u, score in zip(pool, scores, strict=True) if score >= top - 1e-3 * (1 + abs(top))
    ]
    best = min(near, key=lambda u: abs(u[0]))  # the first slowest on a tie
    return list(best), max(0.0, -_worst(rows, best)), True, False


def _solve(
    c: list[float], d: float, lo: list[float], hi: list[float], un: list[float], inv_w: list[float]
) -> tuple[list[float], float, bool, bool]:
    """``(u, c . u, active, feasible)`` for min |u - un|_W^2 s.t. ``c . u >= d``, ``lo <= u <= hi``."""
    m = len(c)
    u0 = [min(max(un[i], lo[i]), hi[i]) for i in range(m)]
    g0 = sum(c[i] * u0[i] for i in range(m))
    if g0 >= d:
        return u0, g0, False, True
    best = [
        hi[i] if c[i] > 0 else lo[i] if c[i] < 0 else min(max(0.0, lo[i]), hi[i]) for i in range(m)
    ]
    g_best = sum(c[i] * best[i] for i in range(m))
    if g_best < d:
        return best, g_best, True, False
    # phi(lam) = c . clip(un + lam e) rises from g0 < d to g_best >= d; find the crossing.
    e = [c[i] * inv_w[i] for i in range(m)]
    breaks = sorted(
        t
        for i in range(m)
        if e[i] != 0.0
        for t in ((lo[i] - un[i]) / e[i], (hi[i] - un[i]) / e[i])
        if t > 0.0
    )
    lam_prev, phi_prev = 0.0, g0
    for lam in breaks:
        phi = sum(c[i] * min(max(un[i] + lam * e[i], lo[i]), hi[i]) for i in range(m))
        if phi >= d:
            lam = lam_prev + (d - phi_prev) * (lam - lam_prev) / (phi - phi_prev)
            break
        lam_prev, phi_prev = lam, phi
    else:  # unreachable in exact arithmetic (phi at the last break is g_best >= d): rounding
        return best, g_best, True, True
    u = [min(max(un[i] + lam * e[i], lo[i]), hi[i]) for i in range(m)]
    return u, sum(c[i] * u[i] for i in range(m)), True, True


def _solve2(
    c: list[float], d: float, lo: list[float], hi: list[float], un: list[float], inv_w: list[float]
) -> tuple[list[float], float, bool, bool]:
    """:func:`_solve` unrolled for two inputs (the filter's hot path; tests check they agree)."""
    c0, c1 = c
    l0, l1 = lo
    h0, h1 = hi
    n0, n1 = un
    u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
    u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
    g = c0 * u0 + c1 * u1
    if g >= d:
        return [u0, u1], g, False, True
    b0 = h0 if c0 > 0 else l0 if c0 < 0 else (l0 if l0 > 0 else h0 if h0 < 0 else 0.0)
    b1 = h1 if c1 > 0 else l1 if c1 < 0 else (l1 if l1 > 0 else h1 if h1 < 0 else 0.0)
    g_best = c0 * b0 + c1 * b1
    if g_best < d:
        return [b0, b1], g_best, True, False
    e0, e1 = c0 * inv_w[0], c1 * inv_w[1]
    breaks = []
    if e0 != 0.0:
        breaks += [t for t in ((l0 - n0) / e0, (h0 - n0) / e0) if t > 0.0]
    if e1 != 0.0:
        breaks += [t for t in ((l1 - n1) / e1, (h1 - n1) / e1) if t > 0.0]
    breaks.sort()
    lam_prev, phi_prev = 0.0, g
    for lam in breaks:
        a0, a1 = n0 + lam * e0, n1 + lam * e1
        phi = c0 * (l0 if a0 < l0 else h0 if a0 > h0 else a0) + c1 * (
            l1 if a1 < l1 else h1 if a1 > h1 else a1
        )
        if phi >= d:
            lam = lam_prev + (d - phi_prev) * (lam - lam_prev) / (phi - phi_prev)
            break
        lam_prev, phi_prev = lam, phi
    else:  # unreachable in exact arithmetic (phi at the last break is g_best >= d): rounding
        return [b0, b1], g_best, True, True
    a0, a1 = n0 + lam * e0, n1 + lam * e1
    u0 = l0 if a0 < l0 else h0 if a0 > h0 else a0
    u1 = l1 if a1 < l1 else h1 if a1 > h1 else a1
    return [u0, u1], c0 * u0 + c1 * u1, True, True


__all__ = ["FilterConfig", "FilterProblem", "FilterResult", "SafetyFilter", "solve"]
