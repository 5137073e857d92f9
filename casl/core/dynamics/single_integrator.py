"""The paper's single integrator in ``R^n``: ``xdot = u``, ``x = (x_1, ..., x_n)``, ``u = (u_1,
..., u_n)``, ``n`` from 2 to :data:`MAX_DIM`. ``n`` is the length of the input bounds; a dataset
whose runs give ``n`` state columns and no bounds gets ``[-1, 1]`` on every axis
(:meth:`SingleIntegrator.params_for_states`). The paper's plane is ``n = 2``, the default."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, model_validator

from casl.core.dynamics.base import Array, ControlAffine
from casl.core.errors import InvalidConfig

MAX_DIM = 8  # the learner's centres and merge cells are tested up to here (bench/fit_scaling.py)


class SingleIntegratorParams(BaseModel):
    """Keyword parameters of :class:`SingleIntegrator` (``dynamics_params`` in files)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    u_min: tuple[float, ...] = (-1.0, -1.0)
    u_max: tuple[float, ...] = (1.0, 1.0)

    @model_validator(mode="after")
    def _one_dimension(self) -> SingleIntegratorParams:
        if len(self.u_min) != len(self.u_max):
            raise ValueError(
                f"u_min has {len(self.u_min)} entries and u_max {len(self.u_max)}: one per axis each"
            )
        if not 2 <= len(self.u_min) <= MAX_DIM:
            raise ValueError(
                f"the single integrator has 2 to {MAX_DIM} axes, got {len(self.u_min)}"
            )
        return self


class SingleIntegrator(ControlAffine):
    """``xdot = u`` in ``R^n``; ``h`` is read at the position itself (``p = x``, ``J = I``)."""

    name = "single_integrator"
    state_dim = 2
    control_dim = 2
    Params = SingleIntegratorParams

    def __init__(self, u_min: ArrayLike = (-1.0, -1.0), u_max: ArrayLike = (1.0, 1.0)):
        n = int(np.size(u_min))
        if not 2 <= n <= MAX_DIM:
            raise InvalidConfig(f"single_integrator: 2 to {MAX_DIM} axes (u_min entries), got {n}")
        self.state_dim = self.control_dim = n
        super().__init__(u_min, u_max)

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return ("x", "y", "z")[: self.state_dim] if self.state_dim <= 3 else _axes(self.state_dim)

    @property
    def control_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(f"u{name}" for name in self.state_names)

    @classmethod
    def params_for_states(cls, n: int) -> dict[str, Any]:
        return {} if n == 2 else {"u_min": (-1.0,) * n, "u_max": (1.0,) * n}

    @property
    def point_dim(self) -> int:
        return self.state_dim

    def barrier_map(self, x: ArrayLike) -> Array:
        return np.asarray(x, dtype=float)

    def barrier_jacobian(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(
            np.eye(self.state_dim), (*x.shape[:-1], self.state_dim, self.state_dim)
        )

    def body_points(self, x: ArrayLike, offsets: ArrayLike) -> Array:
        """The base class's ``p(x) + o`` without its Jacobian products (the filter's hot path)."""
        o = np.asarray(offsets, dtype=float).reshape(-1, self.state_dim)
        return np.asarray(x, dtype=float)[..., None, :] + o

    def body_rates(self, x: ArrayLike, offsets: ArrayLike) -> tuple[Array, Array]:
        """``a = 0``, ``B = I`` at every point: ``J f`` and ``J g`` with ``J = I``, written out."""
        x = np.asarray(x, dtype=float)
        n = self.state_dim
        k = np.asarray(offsets, dtype=float).reshape(-1, n).shape[0]
        lead = (*x.shape[:-1], k)
        return np.zeros((*lead, n)), np.broadcast_to(np.eye(n), (*lead, n, n)).copy()

    def f(self, x: ArrayLike) -> Array:
        return np.zeros_like(np.asarray(x, dtype=float))

    def g(self, x: ArrayLike) -> Array:
        x = np.asarray(x, dtype=float)
        n = self.state_dim
        return np.broadcast_to(np.eye(n), (*x.shape[:-1], n, n)).copy()


def _axes(n: int) -> tuple[str, ...]:
    return tuple(f"x{i + 1}" for i in range(n))
