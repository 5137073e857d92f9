"""The planar single integrator's filter step in Python floats (the paper's system): ``xdot =
u``, ``h`` read at points ``p_k = x + o_k``, so each row is ``c_k = grad h(p_k)`` (``B_k = I``,
``a_k = 0``) and ``d_k`` comes from ``h(p_k)`` alone, as :meth:`casl.SafetyFilter.build` makes
it. ``h`` and ``grad h`` at the points are one call of :class:`casl.core.local_kernel.LocalKernel`,
the rows are solved by :func:`casl.filter.qp._solve_two`; the compiled ``_step.PointStep``
(:func:`casl.filter.compiled.compiled_point_step`) is the same step, operation for operation
(``tests/test_filter_compiled.py``).

With ``FilterConfig.dt`` the input, held for ``dt``, moves the chair exactly to ``x + dt u``,
and the step also keeps ``h(x + dt u + o_k) >= h_k + dt min(d_k, 0)`` at every point: the input
solved if it does, else the largest fraction of it that does, by bisection (``u = 0`` always
does; :class:`casl.FilterConfig`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from casl.core.errors import InvalidConfig
from casl.core.kernel import Array
from casl.core.local_kernel import LocalKernel
from casl.filter.config import HOLD_SLACK, SAMPLED_BISECTIONS
from casl.filter.qp import _solve_two


class _PointRows:
    """The rows and the step of a planar single integrator's filter (module docstring)."""

    def __init__(
        self,
        kernel: LocalKernel,
        offsets: Array,
        *,
        alpha: float,
        level: float,
        recovery: float,
        hold: bool,
        dt: float | None,
        inverse_weights: list[float],
        w2: list[float],
    ):
        self.kernel = kernel
        self.offsets = offsets  # (K, 2)
        self._offsets_t = np.ascontiguousarray(offsets.T)
        self._origin_only = offsets.shape == (1, 2) and not offsets.any()
        self.alpha, self.level, self.recovery = alpha, level, recovery
        self.hold, self.dt = hold, dt
        self._inverse_weights, self._w2 = inverse_weights, w2

    def table(self, x: ArrayLike) -> list[list[float]]:
        """``(dh/dx, dh/dy, h)`` at each barrier point ``x + o_k``, as Python floats."""
        px, py = _state2(x)
        if not (math.isfinite(px) and math.isfinite(py)):
            raise InvalidConfig("the state must be finite")
        return self._at(px, py)

    def _at(self, px: float, py: float) -> list[list[float]]:
        """:meth:`table` at the state ``(px, py)``, finite."""
        if self._origin_only:  # the one point at the state itself: half the numpy calls
            h, gx, gy = self.kernel.point(px, py, px, py)
            return [[gx, gy, h]]
        points = np.array(((px,), (py,))) + self._offsets_t
        h, gx, gy = self.kernel.evaluate(points, px, py).tolist()
        return [list(row) for row in zip(gx, gy, h, strict=True)]

    def step(
        self, x: ArrayLike, lo: list[float], hi: list[float], un: list[float]
    ) -> tuple[list[float], float, bool, bool, float]:
        """``(u, violation, active, feasible, least h)``: :meth:`table`'s rows, ``d_k`` as
        :meth:`casl.SafetyFilter.build` makes it (no drift), solved; then, with ``dt``,
        :meth:`held`."""
        alpha, level, recovery, dt = self.alpha, self.level, self.recovery, self.dt
        rows, floors = [], []
        low = math.inf
        for c0, c1, h in self.table(x):
            if h < low:
                low = h
            if self.hold:
                s = level - h
                d = alpha * (s if s < 0.0 else 0.0) - HOLD_SLACK
            else:
                d = (alpha if h >= level else recovery) * (level - h)
            rows.append((c0, c1, d))
            if dt is not None:
                floors.append(h + dt * (d if d < 0.0 else 0.0))
        u, violation, active, feasible = _solve_two(
            rows, lo, hi, un, self._inverse_weights, self._w2
        )
        if dt is not None and self.held(x, u, floors):
            active = True
        return u, violation, active, feasible, low

    def held(self, x: ArrayLike, u: list[float], floors: list[float]) -> bool:
        """Whether ``u`` (changed in place) had to be cut to keep ``h(x + dt u + o_k) >=
        floors_k`` at every point: the input itself if it does, else the largest fraction ``s``
        of it found by ``SAMPLED_BISECTIONS`` halvings of ``[0, 1]`` (``s = 0`` always does)."""
        px, py = _state2(x)
        dt = self.dt
        assert dt is not None
        u0, u1 = u

        def keeps(s: float) -> bool:
            table = self._at(px + s * dt * u0, py + s * dt * u1)
            return all([row[2] >= f for row, f in zip(table, floors, strict=True)])

        if keeps(1.0):
            return False
        lo, hi = 0.0, 1.0
        for _ in range(SAMPLED_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if keeps(mid):
                lo = mid
            else:
                hi = mid
        u[0], u[1] = lo * u0, lo * u1
        return True


def _state2(x: ArrayLike) -> list[float]:
    """The planar single integrator's state ``(x, y)`` as Python floats."""
    if type(x) is np.ndarray and x.shape == (2,):
        return x.tolist()
    x = np.asarray(x, dtype=float)
    if x.shape != (2,):
        raise InvalidConfig(
            f"the state must have 2 entries (single_integrator), got shape {x.shape}"
        )
    return x.tolist()
