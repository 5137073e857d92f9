"""The wheelchair: a unicycle ``(x, y, heading)`` driven by forward speed ``v`` [m/s] and turn rate
``omega`` [rad/s].

Why a look-ahead point: at the wheel axle the unicycle cannot move sideways, so ``d/dt (x, y)``
does not depend on ``omega`` and a barrier on the position alone can only brake, never steer. On
the point ``p = (x + l cos(heading), y + l sin(heading))`` a distance ``l`` ahead (Olfati-Saber's
near-identity map), ``pdot = B(heading) (v, omega)`` with
``B = [[cos, -l sin], [sin, l cos]]``, which is invertible for ``l > 0``: both inputs enter the
barrier condition, so the safety filter can slow down *and* turn away.

The same holds for any point of the body away from the axle: a body-frame offset ``o = (forward,
left)`` sits at ``p = (x, y) + R(heading) o`` and moves with ``pdot = v (cos, sin) + omega
R(heading) (-o_left, o_forward)``. :meth:`Unicycle.footprint` puts ``n`` such points on the rim of
the chair's round footprint (``radius``), so ``h`` can be kept non-negative on the whole chair
rather than on one point ahead of it (:mod:`casl.learner`, :mod:`casl.filter`). Heading convention:
radians, anticlockwise from the +x axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field

from casl.core.dynamics.base import Array, ControlAffine
from casl.core.errors import InvalidConfig

HEADING_CONVENTION = "rad-ccw-from-x"  # heading in radians, anticlockwise from the +x axis
CHAIR_ACCEL = 1.5  # [m/s^2] the simulated wheelchair's |dv/dt| limit, which bounds its braking


class UnicycleParams(BaseModel):
    """Keyword parameters of :class:`Unicycle` (``dynamics_params`` in files)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    u_min: tuple[float, float] = (-0.5, -1.5)
    u_max: tuple[float, float] = (1.2, 1.5)
    lookahead: float = Field(default=0.3, gt=0, description="barrier point ahead of the axle [m]")
    radius: float = Field(default=0.35, gt=0, description="round footprint's radius [m]")


class Unicycle(ControlAffine):
    """``xdot = (v cos th, v sin th, omega)``; ``h`` lives on the look-ahead point ``lookahead``
    [m]."""

    name = "unicycle"
    state_dim = 3
    control_dim = 2
    state_names = ("x", "y", "heading")
    control_names = ("v", "omega")
    Params = UnicycleParams

    def __init__(
        self,
        u_min: ArrayLike = (-0.5, -1.5),
        u_max: ArrayLike = (1.2, 1.5),
        *,
        lookahead: float = 0.3,
        radius: float = 0.35,
    ):
        super().__init__(u_min, u_max)
        if not lookahead > 0:
            raise InvalidConfig("unicycle: lookahead must be positive (the filter could not steer)")
        if not radius > 0:
            raise InvalidConfig("unicycle: radius (the footprint's) must be positive")
        self.lookahead = float(lookahead)
        self.radius = float(radius)

    @property
    def default_offset(self) -> tuple[float, float]:
        return (self.lookahead, 0.0)

    def footprint(self, n: int = 8) -> Array:
        """``n`` body-frame points evenly on the footprint's rim, the first straight ahead: ``(n,
        2)``."""
        angle = 2.0 * np.pi * np.arange(n) / n
        return self.radius * np.column_stack([np.cos(angle), np.sin(angle)])

    def barrier_map(self, x: ArrayLike) -> Array:
        """The axle ``(x, y)`` (the footprint's centre; the points themselves are
        :meth:`body_points`')."""
        return np.asarray(x, dtype=float)[..., :2].copy()

    def barrier_jacobian(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(np.eye(2, 3), (*x.shape[:-1], 2, 3)).copy()

    def _state_rates(self, x: Array, dt: float) -> Array:
        """Forward differences, the heading's unwrapped (a step across +-pi is a small turn)."""
        unwrapped = x.copy()
        unwrapped[:, 2] = np.unwrap(x[:, 2])
        return super()._state_rates(unwrapped, dt)

    def f(self, x: ArrayLike) -> Array:
        return np.zeros_like(np.asarray(x, dtype=float))

    def g(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        th = x[..., 2]
        g = np.zeros((*x.shape[:-1], 3, 2))
        g[..., 0, 0] = np.cos(th)
        g[..., 1, 0] = np.sin(th)
        g[..., 2, 1] = 1.0
        return g

    def body_points(self, x: ArrayLike, offsets: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        o = np.asarray(offsets, dtype=float).reshape(-1, 2)
        c, s = np.cos(x[..., 2])[..., None], np.sin(x[..., 2])[..., None]
        px = x[..., 0, None] + c * o[:, 0] - s * o[:, 1]
        py = x[..., 1, None] + s * o[:, 0] + c * o[:, 1]
        return np.stack([px, py], axis=-1)

    def body_rates(self, x: ArrayLike, offsets: ArrayLike) -> tuple[Array, Array]:
        x = np.asarray(x, dtype=float)
        o = np.asarray(offsets, dtype=float).reshape(-1, 2)
        c, s = np.cos(x[..., 2])[..., None], np.sin(x[..., 2])[..., None]
        b = np.empty((*x.shape[:-1], len(o), 2, 2))
        b[..., 0, 0], b[..., 1, 0] = c, s  # v moves every point along the heading
        b[..., 0, 1] = -s * o[:, 0] - c * o[:, 1]  # omega turns R(th) o: d/dth R o = R (-o_y, o_x)
        b[..., 1, 1] = c * o[:, 0] - s * o[:, 1]
        return np.zeros((*x.shape[:-1], len(o), 2)), b

    def step(self, x: ArrayLike, u: ArrayLike, dt: float | Array) -> Array:
        """Exact integration for ``u`` held over ``dt`` (arc of a circle; a line when omega ~ 0)."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        v, w = u[..., 0], u[..., 1]
        th = x[..., 2]
        th1 = th + w * dt
        small = np.abs(w) < 1e-9
        w_safe = np.where(small, 1.0, w)
        dx = np.where(small, v * dt * np.cos(th), v / w_safe * (np.sin(th1) - np.sin(th)))
        dy = np.where(small, v * dt * np.sin(th), -v / w_safe * (np.cos(th1) - np.cos(th)))
        heading = (th1 + np.pi) % (2 * np.pi) - np.pi
        return np.stack([x[..., 0] + dx, x[..., 1] + dy, heading], axis=-1)

    def params(self) -> dict[str, object]:
        return {**super().params(), "lookahead": self.lookahead, "radius": self.radius}
