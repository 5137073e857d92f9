"""The real-time control-barrier safety filter on a learned ``h``.

For a state ``x`` and the user's command ``u_nominal`` the filter returns

    u = argmin |u - u_nominal|_W^2
        subject to  grad h(p) . (a(x) + B(x) u) + alpha (h(p) - level) >= 0,   u_min <= u <= u_max

with ``p = barrier_point(x)`` and ``pdot = a + B u`` from :meth:`casl.ControlAffine.barrier_rates`
(for the unicycle, ``p`` is the look-ahead point, so both ``v`` and ``omega`` enter the constraint
and the filter can brake *and* steer). ``W = diag(weights)`` (identity by default). The kept set
is ``{h >= level}``: ``level = 0`` is the learned safe set itself; a positive level keeps a margin
inside it (with the paper's clearance rewards, ``h ~ 5 x`` clearance [m] along the runs, so
``level = 0.5`` asks for about the 0.1 m of the closest successful runs).

One half-space ``c . u >= d`` (``c = B' grad h``, ``d = alpha (level - h) - grad h . a``) and a box:
the KKT conditions give ``u(lam) = clip(u_nominal + lam W^-1 c, u_min, u_max)`` with ``lam >= 0``,
and ``phi(lam) = c . u(lam)`` is piecewise linear and non-decreasing with at most ``2 m``
breakpoints. So the solution is exact and needs no solver:

* ``phi(0) >= d``: the clipped nominal already satisfies the constraint (``active`` False; an
  in-box nominal comes back bit for bit);
* ``max_box c . u >= d``: walk the sorted breakpoints to the segment where ``phi`` crosses ``d``
  and interpolate (``active`` True);
* otherwise no bounded input satisfies the constraint: return the box corner that maximises
  ``c . u`` (the least violation; coordinates with ``c_i = 0`` keep the clipped nominal), with
  ``feasible`` False and the remaining ``violation = d - c . u > 0``. The nominal input is never
  passed through silently.

``filter(x, u_nominal, u_min=..., u_max=...)`` narrows the box for one call, e.g. to what the
wheelchair's acceleration limits allow this step (:meth:`casl.Simulator.input_bounds`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from casl.dynamics import ControlAffine, Unicycle
from casl.errors import InvalidConfig
from casl.kernel import Array
from casl.model import SafetyModel


@dataclass(frozen=True)
class FilterProblem:
    """One step's QP in numbers: min |u - u_nominal|_W^2 s.t. ``c . u >= d``, ``u_min <= u <= u_max``."""

    c: Array  # (m,)
    d: float
    u_min: Array  # (m,)
    u_max: Array  # (m,)
    u_nominal: Array  # (m,)
    weights: Array  # (m,)
    h: float


@dataclass(frozen=True)
class FilterResult:
    """The filtered input and what the filter did."""

    u: Array  # (m,) input to apply
    u_nominal: Array  # (m,) the command it started from
    h: float  # h at the barrier point
    active: bool  # the barrier constraint changed the (box-clipped) command
    feasible: bool  # some bounded input meets the constraint; False: u violates it least
    violation: float  # max(0, d - c . u): how far u falls short of the constraint


class SafetyFilter:
    """``u = argmin |u - u_nominal|^2`` s.t. the barrier condition and the box (module docstring).

    ``alpha``: class-K gain [1/s]; ``u_min``/``u_max``: input box (default: the dynamics');
    ``level``: the level set of ``h`` kept invariant; ``weights``: per-input cost weights (e.g.
    ``(1, 0.05)`` makes turning much cheaper than braking, so the chair steers around an obstacle
    instead of stopping in front of it).
    """

    def __init__(
        self,
        model: SafetyModel,
        dynamics: ControlAffine | None = None,
        *,
        alpha: float = 1.0,
        u_min: ArrayLike | None = None,
        u_max: ArrayLike | None = None,
        level: float = 0.0,
        weights: ArrayLike | None = None,
    ):
        dynamics = dynamics if dynamics is not None else model.dynamics_model()
        if dynamics.name != model.dynamics:
            raise InvalidConfig(f"the model was learned for {model.dynamics!r} dynamics, not {dynamics.name!r}")
        learned = model.dynamics_params.get("lookahead")
        own = getattr(dynamics, "lookahead", None)
        if learned is not None and own is not None and not math.isclose(learned, own):
            raise InvalidConfig(f"the model's h lives on a look-ahead point {learned} m ahead; the dynamics use {own} m")
        if not (math.isfinite(alpha) and alpha > 0):
            raise InvalidConfig(f"alpha must be a positive number, got {alpha}")
        if not math.isfinite(level):
            raise InvalidConfig(f"level must be a finite number, got {level}")
        m = dynamics.control_dim
        self.model = model
        self.dynamics = dynamics
        self.alpha = float(alpha)
        self.level = float(level)
        self.u_min = dynamics.u_min.copy() if u_min is None else np.asarray(u_min, dtype=float).reshape(m)
        self.u_max = dynamics.u_max.copy() if u_max is None else np.asarray(u_max, dtype=float).reshape(m)
        if np.any(self.u_min > self.u_max):
            raise InvalidConfig("u_min must not exceed u_max")
        self.weights = np.ones(m) if weights is None else np.asarray(weights, dtype=float).reshape(m)
        if not np.all(self.weights > 0):
            raise InvalidConfig("weights must be positive")
        self._inverse_weights = (1.0 / self.weights).tolist()
        self._lookahead = float(dynamics.lookahead) if isinstance(dynamics, Unicycle) else None
        self._cx = np.ascontiguousarray(model.centers[:, 0])
        self._cy = np.ascontiguousarray(model.centers[:, 1])
        self._theta = np.ascontiguousarray(model.theta)
        self._bias = float(model.bias)
        self._exponent = -0.5 / model.sigma**2
        self._inv_s2 = 1.0 / model.sigma**2

    def build(
        self, x: ArrayLike, u_nominal: ArrayLike, *, u_min: ArrayLike | None = None, u_max: ArrayLike | None = None
    ) -> FilterProblem:
        """The QP of one step at state ``x`` ``(n,)`` for ``u_nominal`` ``(m,)``."""
        c, d, h = self._constraint(x)
        lo, hi = self._box(u_min, u_max)
        return FilterProblem(
            c=np.array(c),
            d=d,
            u_min=np.array(lo),
            u_max=np.array(hi),
            u_nominal=np.asarray(u_nominal, dtype=float).reshape(self.dynamics.control_dim),
            weights=self.weights,
            h=h,
        )

    def filter(
        self, x: ArrayLike, u_nominal: ArrayLike, *, u_min: ArrayLike | None = None, u_max: ArrayLike | None = None
    ) -> FilterResult:
        """The safe input closest to ``u_nominal`` at state ``x`` (see the module docstring)."""
        c, d, h = self._constraint(x)
        lo, hi = self._box(u_min, u_max)
        nominal = np.asarray(u_nominal, dtype=float).reshape(self.dynamics.control_dim)
        u, g, active, feasible = _solve(c, d, lo, hi, nominal.tolist(), self._inverse_weights)
        return FilterResult(np.array(u), nominal, h, active, feasible, max(0.0, d - g))

    def barrier_condition(self, x: ArrayLike, u: ArrayLike) -> float:
        """``grad h . (a + B u) + alpha (h - level)``: ``>= 0`` when ``u`` is safe at ``x``."""
        c, d, _ = self._constraint(x)
        return sum(ci * ui for ci, ui in zip(c, np.asarray(u, dtype=float).tolist(), strict=True)) - d

    def _box(self, u_min: ArrayLike | None, u_max: ArrayLike | None) -> tuple[list[float], list[float]]:
        lo = self.u_min if u_min is None else np.maximum(self.u_min, u_min)
        hi = self.u_max if u_max is None else np.minimum(self.u_max, u_max)
        if np.any(lo > hi):
            raise InvalidConfig(f"empty input box: u_min {lo.tolist()} exceeds u_max {hi.tolist()}")
        return lo.tolist(), hi.tolist()

    def _h_and_grad(self, px: float, py: float) -> tuple[float, float, float]:
        """:meth:`SafetyModel.h_and_grad` on pre-split centre columns (the hot path)."""
        dx = self._cx - px
        dy = self._cy - py
        w = np.exp((dx * dx + dy * dy) * self._exponent)
        w *= self._theta
        return float(w.sum()) + self._bias, float(w @ dx) * self._inv_s2, float(w @ dy) * self._inv_s2

    def _constraint(self, x: ArrayLike) -> tuple[list[float], float, float]:
        """``(c, d, h)`` of the half-space ``c . u >= d`` at state ``x``."""
        if self._lookahead is not None:  # the unicycle, in scalars: a = 0, B = [[c, -l s], [s, l c]]
            px, py, th = np.asarray(x, dtype=float).reshape(3).tolist()
            ell = self._lookahead
            cos, sin = math.cos(th), math.sin(th)
            h, gx, gy = self._h_and_grad(px + ell * cos, py + ell * sin)
            c = [gx * cos + gy * sin, ell * (gy * cos - gx * sin)]
            return c, self.alpha * (self.level - h), h
        x = np.asarray(x, dtype=float)
        p = self.dynamics.barrier_point(x)
        a, b = self.dynamics.barrier_rates(x)
        h, gx, gy = self._h_and_grad(float(p[0]), float(p[1]))
        grad = np.array([gx, gy])
        return (grad @ b).tolist(), self.alpha * (self.level - h) - float(grad @ a), h


def solve(problem: FilterProblem) -> FilterResult:
    """Exact solution of one :class:`FilterProblem` (breakpoint walk; see the module docstring)."""
    u, g, active, feasible = _solve(
        problem.c.tolist(),
        problem.d,
        problem.u_min.tolist(),
        problem.u_max.tolist(),
        problem.u_nominal.tolist(),
        (1.0 / problem.weights).tolist(),
    )
    return FilterResult(np.array(u), problem.u_nominal, problem.h, active, feasible, max(0.0, problem.d - g))


def _solve(
    c: list[float], d: float, lo: list[float], hi: list[float], un: list[float], inv_w: list[float]
) -> tuple[list[float], float, bool, bool]:
    """``(u, c . u, active, feasible)`` for min |u - un|_W^2 s.t. ``c . u >= d``, ``lo <= u <= hi``."""
    m = len(c)
    u0 = [min(max(un[i], lo[i]), hi[i]) for i in range(m)]
    g0 = sum(c[i] * u0[i] for i in range(m))
    if g0 >= d:
        return u0, g0, False, True
    best = [hi[i] if c[i] > 0 else lo[i] if c[i] < 0 else u0[i] for i in range(m)]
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


__all__ = ["FilterProblem", "FilterResult", "SafetyFilter", "solve"]
