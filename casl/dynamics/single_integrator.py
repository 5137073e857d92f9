"""The paper's 2-D single integrator: ``xdot = u``, ``x = (x, y)``, ``u = (ux, uy)``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict

from casl.dynamics.base import Array, ControlAffine


class SingleIntegratorParams(BaseModel):
    """Keyword parameters of :class:`SingleIntegrator` (``dynamics_params`` in files)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    u_min: tuple[float, float] = (-1.0, -1.0)
    u_max: tuple[float, float] = (1.0, 1.0)


class SingleIntegrator(ControlAffine):
    """``xdot = u`` on the plane; ``h`` is read at the position itself (``p = x``)."""

    name = "single_integrator"
    state_dim = 2
    control_dim = 2
    Params = SingleIntegratorParams

    def __init__(self, u_min: ArrayLike = (-1.0, -1.0), u_max: ArrayLike = (1.0, 1.0)):
        super().__init__(u_min, u_max)

    def f(self, x: ArrayLike) -> Array:
        return np.zeros_like(np.asarray(x, dtype=float))

    def g(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(np.eye(2), (*x.shape[:-1], 2, 2)).copy()
