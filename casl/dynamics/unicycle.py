"""The wheelchair: a unicycle ``(x, y, heading)`` driven by forward speed ``v`` [m/s] and turn rate
``omega`` [rad/s].

Why a look-ahead point: at the wheel axle the unicycle cannot move sideways, so ``d/dt (x, y)``
does not depend on ``omega`` and a barrier on the position alone can only brake, never steer. On
the point ``p = (x + l cos(heading), y + l sin(heading))`` a distance ``l`` ahead (Olfati-Saber's
near-identity map), ``pdot = B(heading) (v, omega)`` with
``B = [[cos, -l sin], [sin, l cos]]``, which is invertible for ``l > 0``: both inputs enter the
barrier condition, so the safety filter can slow down *and* turn away. ``h`` is learned and
evaluated on ``p``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from casl.dynamics.base import Array, ControlAffine


class Unicycle(ControlAffine):
    """``xdot = (v cos th, v sin th, omega)``; ``h`` lives on the look-ahead point ``lookahead`` [m]."""

    name = "unicycle"
    state_dim = 3
    control_dim = 2

    def __init__(
        self,
        u_min: ArrayLike = (-0.5, -1.5),
        u_max: ArrayLike = (1.2, 1.5),
        *,
        lookahead: float = 0.3,
    ):
        super().__init__(u_min, u_max)
        if not lookahead > 0:
            raise ValueError("unicycle: lookahead must be positive (the filter could not steer)")
        self.lookahead = float(lookahead)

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

    def barrier_point(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        th = x[..., 2]
        return np.stack(
            [x[..., 0] + self.lookahead * np.cos(th), x[..., 1] + self.lookahead * np.sin(th)],
            axis=-1,
        )

    def barrier_rates(self, x: ArrayLike) -> tuple[Array, Array]:
        x = np.asarray(x, dtype=float)
        th = x[..., 2]
        c, s, ahead = np.cos(th), np.sin(th), self.lookahead
        b = np.empty((*x.shape[:-1], 2, 2))
        b[..., 0, 0], b[..., 0, 1] = c, -ahead * s
        b[..., 1, 0], b[..., 1, 1] = s, ahead * c
        return np.zeros((*x.shape[:-1], 2)), b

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
        return {**super().params(), "lookahead": self.lookahead}
