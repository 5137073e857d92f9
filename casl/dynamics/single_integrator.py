"""The paper's 2-D single integrator: ``xdot = u``, ``x = (x, y)``, ``u = (ux, uy)``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from casl.dynamics.base import Array, ControlAffine


class SingleIntegrator(ControlAffine):
    """``xdot = u`` on the plane; ``h`` is defined on the position itself (``p = x``)."""

    name = "single_integrator"
    state_dim = 2
    control_dim = 2

    def __init__(self, u_min: ArrayLike = (-1.0, -1.0), u_max: ArrayLike = (1.0, 1.0)):
        super().__init__(u_min, u_max)

    def f(self, x: ArrayLike) -> Array:
        return np.zeros_like(np.asarray(x, dtype=float))

    def g(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(np.eye(2), (*x.shape[:-1], 2, 2)).copy()

    def barrier_point(self, x: ArrayLike) -> Array:
        return np.asarray(x, dtype=float)[..., :2].copy()

    def barrier_rates(self, x: ArrayLike) -> tuple[Array, Array]:
        x = np.asarray(x, dtype=float)
        return np.zeros((*x.shape[:-1], 2)), self.g(x)
