"""The assist, :class:`SafetyFilter`: builds each step's rows ``c_k . u >= d_k`` from ``h`` and
``grad h`` at the model's barrier points and solves them (:mod:`casl.filter.qp`).

``filter(x, u_nominal, u_min=..., u_max=...)`` narrows the box for one call, e.g. to what the
wheelchair's acceleration limits allow this step (:meth:`casl.Simulator.input_bounds`).

For the unicycle, and for the planar single integrator (the paper's system,
:mod:`casl.filter.points`), on a lattice model the step is one call into the compiled step
(:mod:`casl.filter.compiled`, a few microseconds) where the installation has it. Otherwise it
takes tens of microseconds, and on arrays this small a numpy call's fixed cost (about a
microsecond) outweighs its arithmetic: ``h`` and ``grad h`` at the points come from a handful of
calls (:mod:`casl.core.local_kernel`), and the rows are then solved as Python floats (an operation
~30 ns), first checking whether the clipped nominal already meets them all. The two are the same
step (``tests/test_filter_compiled.py``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casl.core.backends import Backend, use_compiled
from casl.core.dynamics import ControlAffine, SingleIntegrator, Unicycle
from casl.core.errors import BackendUnavailable, InvalidConfig
from casl.core.kernel import Array
from casl.core.local_kernel import LocalKernel
from casl.core.margin_model import AnyModel, on_floor
from casl.core.model import SafetyModel
from casl.data.world import World
from casl.filter.compiled import compiled_point_step, compiled_step, has_step
from casl.filter.config import HOLD_SLACK, STRAIGHT_AHEAD, FilterConfig, held_speed
from casl.filter.points import _PointRows, _state2
from casl.filter.problem import FilterProblem, FilterResult
from casl.filter.qp import _solve2, _solve_polygon, _solve_rows
from casl.filter.sectors import FRONT, REAR, _HeadingSectors
from casl.filter.way_out import WayOut, way_out


class SafetyFilter:
    """The assist: ``u = argmin |u - u_nominal|_W^2`` s.t. the barrier condition at every barrier
    point and the input box (:mod:`casl.filter`).

    ``SafetyFilter(model)`` builds it from the model's own dynamics and :class:`FilterConfig`'s
    defaults. ``world``: the world the chair is in, which a margins model
    (:class:`casl.core.margin_model.MarginModel`) needs to read ``h`` from its geometry
    (``SafetyFilter(model, world=world)``; a positional model ignores it). ``dynamics``: the robot's
    dynamics (must match the model's, parameters included); ``config``: the settings; ``alpha``,
    ``recovery``, ``level``, ``weights`` (per-input cost weights, e.g. ``(1, 0.02)``),
    ``u_min``/``u_max`` (the input box, default the dynamics'): overrides. The box's top speed is at
    most :meth:`FilterConfig.top_speed` (``top_speed``). ``backend``: ``"auto"`` (the compiled step
    where there is one), ``"compiled"`` (raise :class:`~casl.core.errors.BackendUnavailable` where
    not) or ``"python"`` (:mod:`casl.core.backends`).
    """

    def __init__(
        self,
        model: AnyModel,
        dynamics: ControlAffine | None = None,
        *,
        world: World | None = None,
        config: FilterConfig | None = None,
        alpha: float | None = None,
        recovery: float | None = None,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        level: float | None = None,
        weights: ArrayLike | None = None,
        backend: Backend = "auto",
    ):
        self.world = world
        model = on_floor(model, world)  # a margins model: h drawn on this world's floor
        self._use_compiled = use_compiled(backend, has_step(), "filter step")
        self.backend = backend
        dynamics = dynamics if dynamics is not None else model.dynamics_model()
        _check_match(model, dynamics)
        cfg = config or FilterConfig()
        alpha = cfg.alpha if alpha is None else alpha
        recovery = cfg.recovery if recovery is None else recovery
        level = cfg.level if level is None else level
        level = _reachable_level(model, level)
        for name, gain in (("alpha", alpha), ("recovery", recovery)):
            if not (math.isfinite(gain) and gain > 0):
                raise InvalidConfig(f"{name} must be a positive number, got {gain}")
        if not math.isfinite(level):
            raise InvalidConfig(f"level must be a finite number, got {level}")
        m = dynamics.control_dim
        self.model = model
        self.dynamics = dynamics
        self.config = cfg
        self.alpha = float(alpha)
        self.recovery = float(recovery)
        self.level = float(level)
        self.below_level = cfg.below_level
        self._hold = cfg.below_level == "hold"
        # the chair's own front rim guards driving forward (FilterConfig.front_level), with hold
        self._front_level = cfg.front_level if self._hold else None
        # held while driving straight ahead: a turn toward the way out (unicycle, hold only)
        self._steer = bool(cfg.steer_when_held and self._hold and isinstance(dynamics, Unicycle))
        # below the level of a margins model, a creep on toward a surface (unicycle, hold only)
        self._creep = (
            float(cfg.creep_speed)
            if cfg.creep_speed is not None
            and self._hold
            and isinstance(dynamics, Unicycle)
            and _is_margins(model)
            else 0.0
        )
        self.creep_speed: float | None = self._creep or None  # None: held below the level
        self._last_way_out: tuple[Array, WayOut | None] | None = None
        self._has_rear = bool(np.any(model.points.rear_flags))
        self.u_min = (
            dynamics.u_min.copy() if u_min is None else np.asarray(u_min, dtype=float).reshape(m)
        )
        self.u_max = (
            dynamics.u_max.copy() if u_max is None else np.asarray(u_max, dtype=float).reshape(m)
        )
        if np.any(self.u_min > self.u_max):
            raise InvalidConfig("u_min must not exceed u_max")
        self.top_speed = cfg.top_speed(dynamics)
        self._fastest = float(self.u_max[0])  # the box's own, above the top speed
        if self.top_speed is not None:  # no faster than it can stop within its look-ahead
            self.u_max[0] = max(min(self.u_max[0], self.top_speed), self.u_min[0])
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
        # beyond the plane (the n-D single integrator) h and its gradient come from the model's
        # own sums at the one barrier point: the local kernel's lattice windows are planar
        self._planar = model.dim == 2
        reach = float(
            np.max(np.linalg.norm(self._anchors, axis=1) + np.linalg.norm(self._rims, axis=1))
        )
        self._kernel = LocalKernel(model, reach=reach) if self._planar else None
        self._sectors = (
            _HeadingSectors(model.points, self._kernel, front=self._front_level is not None)
            if isinstance(dynamics, Unicycle) and self._kernel is not None
            else None
        )
        # the planar single integrator: h read at p_k = x + o_k, so c_k = grad h(p_k) (B_k = I,
        # a_k = 0), its step in Python floats (casl.filter.points) or compiled
        self._points = (
            _PointRows(
                self._kernel,
                np.ascontiguousarray(self._anchors + self._rims),
                alpha=self.alpha,
                level=self.level,
                recovery=self.recovery,
                hold=self._hold,
                dt=cfg.dt,
                inverse_weights=self._inverse_weights,
                w2=self._w2,
            )
            if isinstance(dynamics, SingleIntegrator) and self._kernel is not None
            else None
        )
        self._dt = cfg.dt
        if self._dt is not None and self._points is None:
            raise InvalidConfig(
                "dt (the sampled-data check) is for the planar single integrator, whose held "
                f"input moves it exactly to x + dt u; not for {dynamics.name} in {model.dim}-D"
            )
        self._compiled = self._compile()
        if backend == "compiled" and self._compiled is None:
            raise BackendUnavailable(
                "the compiled filter step needs a unicycle or a planar single integrator on a "
                "lattice model; use 'auto'"
            )

    def _compile(self) -> Any | None:
        """The compiled step for this filter (:mod:`casl.filter.compiled`), or ``None``."""
        if self._points is not None and self._use_compiled:
            return self._compile_point()
        if self._sectors is None or not self._use_compiled:
            return None
        assert self._kernel is not None  # sectors exist only with the planar kernel
        return compiled_step(
            self._kernel,
            self._sectors,
            bias=self._bias,
            alpha=self.alpha,
            level=self.level,
            recovery=self.recovery,
            hold=self._hold,
            front_level=self._front_level,
            creep=self._creep,
            w2=self._w2,
            inverse_weights=self._inverse_weights,
        )

    def _compile_point(self) -> Any | None:
        """The planar single integrator's compiled step, or ``None``."""
        assert self._kernel is not None and self._points is not None
        return compiled_point_step(
            self._kernel,
            self._points.offsets,
            bias=self._bias,
            alpha=self.alpha,
            level=self.level,
            recovery=self.recovery,
            hold=self._hold,
            w2=self._w2,
            inverse_weights=self._inverse_weights,
        )

    def __getstate__(self) -> dict[str, Any]:
        # The compiled step holds C memory, which does not pickle: it is built again on loading.
        state = self.__dict__.copy()
        state["_compiled"] = self._compiled is not None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._compiled = self._compile() if state.get("_compiled") else None

    @property
    def compiled(self) -> bool:
        """Whether :meth:`filter` runs the compiled step (:mod:`casl.filter.compiled`): a
        unicycle or a planar single integrator on a lattice model, in an installation built
        with it."""
        return self._compiled is not None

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
        """The safe input closest to ``u_nominal`` at state ``x`` (:mod:`casl.filter`); held
        while driving straight ahead, a turn toward the way out
        (:attr:`FilterConfig.steer_when_held`)."""
        result = self._step(x, u_nominal, u_min=u_min, u_max=u_max)
        if self._steer and _held_straight_ahead(result, self._creep):
            return self._steer_out(x, result, u_min, u_max)
        return result

    def _steer_out(
        self,
        x: ArrayLike,
        held: FilterResult,
        u_min: ArrayLike | None,
        u_max: ArrayLike | None,
    ) -> FilterResult:
        """The turn on the spot toward the way out from ``x``, at half the filter's fastest turn
        (within this call's box), in place of the ``held`` step; ``held`` itself where the way out
        is no turn or the box allows none that way."""
        out = self._cached_way_out(x)
        if out is None or out.move not in ("left", "right"):
            return held
        rate = 0.5 * float(self.u_max[1] if out.move == "left" else self.u_min[1])
        turned = self._step(x, (0.0, rate), u_min=u_min, u_max=u_max)
        if turned.u[1] * rate <= 0.0 or abs(turned.u[0]) > abs(held.u[0]) + 1e-12:
            return held
        return replace(turned, u_nominal=held.u_nominal, active=True, steered=out.move)

    def _cached_way_out(self, x: ArrayLike) -> WayOut | None:
        """:func:`way_out` from ``x``, or the last one found where the chair was within
        ``WAY_OUT_REUSE`` of ``x``: a chair held in place asks every step, and a search takes
        up to 37 steps (0.2-0.6 ms against 20 us)."""
        state = np.asarray(x, dtype=float).reshape(3)
        last = self._last_way_out
        if last is not None:
            near, turned = WAY_OUT_REUSE
            dx, dy, dth = state - last[0]
            if math.hypot(dx, dy) <= near and abs(math.remainder(dth, math.tau)) <= turned:
                return last[1]
        out = way_out(self, state)
        self._last_way_out = (state.copy(), out)  # one assignment: safe beside other threads
        return out

    def _step(
        self,
        x: ArrayLike,
        u_nominal: ArrayLike,
        *,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
    ) -> FilterResult:
        """The QP's step alone: the safe input closest to ``u_nominal`` at ``x``."""
        lo, hi = self._box(u_min, u_max)
        nominal = np.asarray(u_nominal, dtype=float)
        if nominal.shape != self._u_shape:
            nominal = nominal.reshape(self._u_shape)
        if self._points is not None:  # the planar single integrator
            if self._compiled is not None:
                px, py = _state2(x)
                n0, n1 = nominal.tolist()
                u0, u1, violation, active, feasible, h = self._compiled.step(
                    px, py, lo[0], lo[1], hi[0], hi[1], n0, n1, self._dt or 0.0
                )
                return FilterResult(np.array((u0, u1)), nominal, h, active, feasible, violation)
            u, violation, active, feasible, h = self._points.step(x, lo, hi, nominal.tolist())
            return FilterResult(np.array(u), nominal, h, active, feasible, violation)
        if self._compiled is not None:  # the hot path, compiled: the same step in one call
            px, py, th = _state3(x)
            n0, n1 = nominal.tolist()
            u0, u1, violation, active, feasible, h = self._compiled.step(
                px, py, th, lo[0], lo[1], hi[0], hi[1], n0, n1
            )
            return FilterResult(np.array((u0, u1)), nominal, h, active, feasible, violation)
        if self._sectors is not None:  # rows as Python floats, solved as such
            u, violation, active, feasible, h = self._footprint_step(x, lo, hi, nominal.tolist())
        else:
            c, d, h = self._constraints(x)
            u, violation, active, feasible = _solve_rows(
                c, d, np.array(lo), np.array(hi), nominal, self._inverse_weights, self._sqrt_w
            )
        return FilterResult(np.array(u), nominal, h, active, feasible, violation)

    def barrier_condition(self, x: ArrayLike, u: ArrayLike) -> float:
        """``min_k c_k . u - d_k`` over the rows that bind ``u``: ``>= 0`` when ``u`` is safe at
        ``x``. With ``below_level="hold"`` an input that does not drive forward is bound by the
        rear rows only (``v <= 0``; with no rear points, ``v = 0`` by no row:
        :class:`FilterConfig`); ``inf`` if no row binds it."""
        c, d, _, rear = self._constraints_rear(x)
        u = np.asarray(u, dtype=float).reshape(self._u_shape)
        if self._hold and self._sectors is not None:
            if u[0] <= 0.0 if self._has_rear else u[0] == 0.0:
                c, d = c[rear], d[rear]
        return float(np.min(c @ u - d)) if len(d) else math.inf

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
        if lo[0] > hi[0] and self.top_speed is not None and lo[0] <= self._fastest:
            hi = [lo[0], *hi[1:]]  # a chair still faster than the top speed slows down at most this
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

    def _footprint_table(self, x: ArrayLike) -> tuple[list[list[float]], list[int]]:
        """``(grad h . (cos, sin), l_k grad h . (-sin, cos), h - bias)`` at each barrier point in
        use at the unicycle's state ``x`` (in closed form: ``a = 0``, ``B_k = [[cos, -l_k sin],
        [sin, l_k cos]]``, so these are ``c_k``), and each point's kind
        (:mod:`casl.filter.sectors`: carried, rear or front)."""
        px, py, th = _state3(x)
        assert self._sectors is not None
        sector = self._sectors.at(th)
        assert self._kernel is not None
        rows = self._kernel.footprint_rows(sector.points, px, py, math.cos(th), math.sin(th))
        return rows.tolist(), sector.kinds

    def _front_d(self, h: float) -> float | None:
        """A front point's ``d`` (``c0 v >= d``): ``h`` falls toward ``front_level`` at most at
        ``alpha``, below it not at all, and below 0 (floor the model calls unsafe, where holding
        would trap the chair) the point binds nothing: ``None`` (:class:`FilterConfig`)."""
        front = self._front_level
        assert front is not None
        if h < 0.0:
            return None
        return (self.alpha * (front - h) if h >= front else 0.0) - HOLD_SLACK

    def _hold_d(self, c0: float, h: float) -> float:
        """A barrier point's ``d`` with ``below_level="hold"``: ``h`` falls toward the level at
        most at ``alpha`` and below it not at all, or, with a creep (``FilterConfig.creep_speed``),
        at most ``creep |c0|`` or ``alpha h``, whichever asks less."""
        d = self._alpha_level - self.alpha * h if h >= self.level else 0.0
        if self._creep and h > 0.0:
            allowed = min(self._creep * abs(c0), self.alpha * h)
            if -allowed < d:
                d = -allowed
        return d - HOLD_SLACK

    def _footprint_rows(
        self, x: ArrayLike
    ) -> tuple[list[tuple[float, float, float]], float, list[bool]]:
        """The unicycle's rows ``(c_k0, c_k1, d_k)`` of ``C u >= d`` at state ``x`` as Python
        floats, the least ``h`` over the barrier points, and which rows are rear points'."""
        table, kinds = self._footprint_table(x)
        bias, alpha, alpha_level = self._bias, self.alpha, self._alpha_level
        level, recovery, hold = self.level, self.recovery, self._hold
        rows, rears = [], []
        low = math.inf
        for (c0, c1, h), kind in zip(table, kinds, strict=True):
            h += bias
            if h < low:
                low = h
            rear = kind == REAR
            if rear and not c0 > 0.0:  # a rear point guards reversing only (casl.filter.sectors)
                continue
            if kind == FRONT:  # the chair's own front rim guards driving forward only
                front_d = self._front_d(h) if c0 < 0.0 else None
                if front_d is not None:
                    rows.append((c0, c1, front_d))
                    rears.append(False)
                continue
            if hold:
                d = self._hold_d(c0, h)
            else:
                d = alpha_level - alpha * h if h >= level else recovery * (level - h)
                if rear and d > 0.0:  # below the level it forbids reversing; it asks no climb
                    d = 0.0
            rows.append((c0, c1, d))
            rears.append(rear)
        return rows, low, rears

    def _footprint_step(
        self, x: ArrayLike, lo: list[float], hi: list[float], un: list[float]
    ) -> tuple[list[float], float, bool, bool, float]:
        """:meth:`_footprint_rows` and :func:`casl.filter.qp._solve_two` in one pass over the rows:
        each row is made, kept only if some box input violates it, and checked at the clipped
        nominal. With ``below_level="hold"`` the input is the nearest of two sets: every row, or
        ``v <= 0`` and the rear rows only (:class:`FilterConfig`)."""
        table, kinds = self._footprint_table(x)
        bias, alpha, alpha_level = self._bias, self.alpha, self._alpha_level
        level, recovery, hold = self.level, self.recovery, self._hold
        (l0, l1), (h0, h1), (n0, n1) = lo, hi, un
        u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
        u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
        binding, behind = [], []
        meets = meets_behind = True
        low = math.inf
        for (c0, c1, h), kind in zip(table, kinds, strict=True):
            h += bias
            if h < low:
                low = h
            rear = kind == REAR
            if rear and not c0 > 0.0:  # as in _footprint_rows
                continue
            if kind == FRONT:
                front_d = self._front_d(h) if c0 < 0.0 else None
                if front_d is None:
                    continue
                d = front_d
            elif hold:
                d = self._hold_d(c0, h)
            else:
                d = alpha_level - alpha * h if h >= level else recovery * (level - h)
                if rear and d > 0.0:
                    d = 0.0
            if (c0 * l0 if c0 >= 0 else c0 * h0) + (c1 * l1 if c1 >= 0 else c1 * h1) < d:
                binding.append((c0, c1, d))
                ok = c0 * u0 + c1 * u1 - d >= 0.0
                if not ok:
                    meets = False
                if rear:
                    behind.append((c0, c1, d))
                    if not ok:
                        meets_behind = False
        if meets or (hold and meets_behind and (u0 <= 0.0 if self._has_rear else u0 == 0.0)):
            return [u0, u1], 0.0, False, True, low  # rows no box input violates are met too
        u, violation, active, feasible = self._solve_binding(binding, lo, hi, un)
        # or the inputs that do not drive forward: v <= 0 under the rear rows, or, with no rear
        # points (h on one look-ahead point), v = 0 (turning in place) under no row
        still = h0 if h0 < 0.0 else 0.0
        slowest = l0 if self._has_rear else still
        if hold and l0 <= still and (self._has_rear or still == 0.0):
            back = [slowest, l1], [still, h1]
            v, v_violation, _, v_feasible = self._solve_binding(behind, *back, un)
            w0, w1 = self._w2
            if v_feasible and (
                not feasible
                or w0 * (v[0] - n0) * (v[0] - n0) + w1 * (v[1] - n1) * (v[1] - n1)
                < w0 * (u[0] - n0) * (u[0] - n0) + w1 * (u[1] - n1) * (u[1] - n1)
            ):
                return v, v_violation, True, True, low
        return u, violation, active, feasible, low

    def _solve_binding(
        self,
        rows: list[tuple[float, float, float]],
        lo: list[float],
        hi: list[float],
        un: list[float],
    ) -> tuple[list[float], float, bool, bool]:
        """The QP on rows that bind somewhere in the box (:mod:`casl.filter.qp`)."""
        if not rows:
            (l0, l1), (h0, h1), (n0, n1) = lo, hi, un
            u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
            u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
            return [u0, u1], 0.0, False, True
        if len(rows) == 1:
            a0, a1, di = rows[0]
            u, g, active, feasible = _solve2([a0, a1], di, lo, hi, un, self._inverse_weights)
            return u, max(0.0, di - g), active, feasible
        return _solve_polygon(rows, lo, hi, un, self._w2)

    def _constraints(self, x: ArrayLike) -> tuple[Array, Array, float]:
        """``(C (K, m), d (K,), least h)`` of the half-planes ``C u >= d`` at state ``x``."""
        c, d, h, _ = self._constraints_rear(x)
        return c, d, h

    def _constraints_rear(self, x: ArrayLike) -> tuple[Array, Array, float, Array]:
        """:meth:`_constraints` and which rows are rear points' (``(K,)`` bools)."""
        if self._sectors is not None:
            rows, low, rears = self._footprint_rows(x)
            table = np.array(rows, dtype=float).reshape(-1, 3)
            return table[:, :2].copy(), table[:, 2].copy(), low, np.array(rears, dtype=bool)
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dynamics.state_dim,):
            raise InvalidConfig(
                f"the state must have {self.dynamics.state_dim} entries "
                f"({self.dynamics.name}), got shape {x.shape}"
            )
        points = self.dynamics.body_points(x, self._anchors) + self._rims
        a, b = self.dynamics.body_rates(x, self._anchors)
        if self._kernel is None:
            h, g = self.model.h(points), self.model.grad(points)
        else:
            hg = self._kernel.evaluate(np.ascontiguousarray(points.T), float(x[0]), float(x[1]))
            h, g = hg[0], hg[1:].T
        c = np.einsum("kp,kpm->km", g, b)
        drift = np.einsum("kp,kp->k", g, a)
        if self._hold:
            d = self.alpha * np.minimum(self.level - h, 0.0)
            if self._creep:
                allowed = np.minimum(self._creep * np.abs(c[:, 0]), self.alpha * h)
                d = np.where(h > 0.0, np.minimum(d, -allowed), d)
            d = d - HOLD_SLACK - drift
        else:
            gain = np.where(h >= self.level, self.alpha, self.recovery)
            d = gain * (self.level - h) - drift
        return c, d, float(h.min()), np.zeros(len(h), dtype=bool)

    def way_out(self, x: ArrayLike) -> WayOut | None:
        """The move this assist lets through from state ``x``, in plain words ("turn left to get
        out"): :func:`casl.filter.way_out.way_out`."""
        return way_out(self, x)

    def feasible(self, x: ArrayLike) -> bool:
        """Whether some input of the box meets every row of the barrier condition at state ``x``
        (what :func:`casl.verify` certifies over whole cells)."""
        c, d, _ = self._constraints(x)
        zero = np.minimum(np.maximum(0.0, self.u_min), self.u_max)
        *_, ok = _solve_rows(
            c, d, self.u_min, self.u_max, zero, self._inverse_weights, self._sqrt_w
        )
        return ok


# [m], [rad]: a way out found this near the chair's pose is reused for the turn toward it
WAY_OUT_REUSE = (0.01, math.radians(2.0))


def _held_straight_ahead(result: FilterResult, creep: float = 0.0) -> bool:
    """Whether a step held a straight-ahead forward command (:attr:`FilterConfig.steer_when_held`):
    it let through at most ``HELD_FORWARD_SHARE`` of the asked speed (and, with a ``creep``
    below the level, of the creep speed: a chair let on slowly through a door narrower than the
    person's margin is not held, and turned toward a way out it left the door), the person asked
    a turn of at most ``STRAIGHT_AHEAD``, and every barrier point is on floor the model calls
    safe (below 0 the rows on the chair's own front rim bind nothing, so a way out found there
    is unguarded)."""
    v, omega = float(result.u_nominal[0]), float(result.u_nominal[1])
    return (
        result.active
        and result.h >= 0.0
        and v > 0.0
        and abs(omega) <= STRAIGHT_AHEAD
        and float(result.u[0]) <= held_speed(v, creep)
    )


def _is_margins(model: SafetyModel) -> bool:
    """Whether ``model`` is a margins model drawn on a floor (its ``h`` read from the world's
    geometry, :meth:`casl.core.margin_model.MarginModel.for_world`)."""
    return bool(model.info.get("margins"))


def _reachable_level(model: SafetyModel, level: float) -> float:
    """``level``, but for a margins model at most half its ``h`` with the most room: a person
    who rated every run too close has ``h`` below the level everywhere, and a level above all
    of ``h`` would hold the chair wherever it is (docs/margins.md)."""
    highest = (model.info.get("margins") or {}).get("highest")
    if isinstance(highest, int | float) and math.isfinite(highest) and highest > 0:
        return min(level, 0.5 * float(highest))
    return level


def _state3(x: ArrayLike) -> list[float]:
    """The unicycle's state ``(x, y, heading)`` as Python floats."""
    if type(x) is np.ndarray and x.shape == (3,):
        return x.tolist()
    return np.asarray(x, dtype=float).reshape(3).tolist()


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
