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
  ``c . u`` (the least violation), with ``feasible`` False and the remaining
  ``violation = d - c . u > 0``. Inputs with ``c_i = 0`` do not change the violation; they are set
  to the bounded value nearest zero (a filter that cannot tell which way is safe stops rather
  than carrying on). The nominal input is never passed through silently.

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
        self._lo, self._hi = self.u_min.tolist(), self.u_max.tolist()
        self._u_shape = (m,)
        centres, theta = model.centers, model.theta
        self._k = -0.5 / model.sigma**2
        self._minus_2k_centres = np.ascontiguousarray(-2.0 * self._k * centres)
        self._k_c2 = self._k * np.einsum("ij,ij->i", centres, centres)
        self._moments = np.ascontiguousarray(np.vstack([theta, theta * centres[:, 0], theta * centres[:, 1]]))
        self._p = np.empty(2)
        self._bias = float(model.bias)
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
        if u_min is None and u_max is None:
            lo, hi = self._lo, self._hi
        else:
            lo, hi = self._box(u_min, u_max)
        nominal = np.asarray(u_nominal, dtype=float)
        if nominal.shape != self._u_shape:
            nominal = nominal.reshape(self._u_shape)
        if len(c) == 2:
            u, g, active, feasible = _solve2(c, d, lo, hi, nominal.tolist(), self._inverse_weights)
        else:
            u, g, active, feasible = _solve(c, d, lo, hi, nominal.tolist(), self._inverse_weights)
        return FilterResult(np.array(u), nominal, h, active, feasible, max(0.0, d - g))

    def barrier_condition(self, x: ArrayLike, u: ArrayLike) -> float:
        """``grad h . (a + B u) + alpha (h - level)``: ``>= 0`` when ``u`` is safe at ``x``."""
        c, d, _ = self._constraint(x)
        return sum(ci * ui for ci, ui in zip(c, np.asarray(u, dtype=float).tolist(), strict=True)) - d

    def _box(self, u_min: ArrayLike | None, u_max: ArrayLike | None) -> tuple[list[float], list[float]]:
        lo = self._lo if u_min is None else [max(a, b) for a, b in zip(self._lo, np.asarray(u_min, dtype=float).reshape(self._u_shape).tolist(), strict=True)]
        hi = self._hi if u_max is None else [min(a, b) for a, b in zip(self._hi, np.asarray(u_max, dtype=float).reshape(self._u_shape).tolist(), strict=True)]
        if any(a > b for a, b in zip(lo, hi, strict=True)):
            raise InvalidConfig(f"empty input box: u_min {lo} exceeds u_max {hi}")
        return lo, hi

    def _h_and_grad(self, px: float, py: float) -> tuple[float, float, float]:
        """:meth:`SafetyModel.h_and_grad` in six array operations (the hot path).

        With ``k = -1 / (2 sigma^2)``: ``w_i = theta_i exp(k |c_i - p|^2)`` and
        ``k |c_i - p|^2 = k |c_i|^2 - 2 k c_i . p + k |p|^2``, so one matrix-vector product gives
        every exponent; a second gives ``sum w``, ``sum w c_x`` and ``sum w c_y``, from which
        ``grad h = (sum w (c - p)) / sigma^2``.
        """
        p = self._p
        p[0], p[1] = px, py
        arg = self._minus_2k_centres @ p
        arg += self._k_c2
        arg += self._k * (px * px + py * py)
        np.exp(arg, out=arg)
        s0, sx, sy = (self._moments @ arg).tolist()
        return s0 + self._bias, (sx - s0 * px) * self._inv_s2, (sy - s0 * py) * self._inv_s2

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
    best = [hi[i] if c[i] > 0 else lo[i] if c[i] < 0 else min(max(0.0, lo[i]), hi[i]) for i in range(m)]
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
        phi = c0 * (l0 if a0 < l0 else h0 if a0 > h0 else a0) + c1 * (l1 if a1 < l1 else h1 if a1 > h1 else a1)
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


__all__ = ["FilterProblem", "FilterResult", "SafetyFilter", "solve"]
