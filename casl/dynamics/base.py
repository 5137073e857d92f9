"""The control-affine dynamics contract shared by every model.

A model is ``xdot = f(x) + g(x) u`` with state ``x: (n,)``, control ``u: (m,)`` and box bounds
``u_min <= u <= u_max``. Time is in seconds. Every method also accepts a stack of states ``(k, n)``
(and controls ``(k, m)``) and is vectorised over the leading axis.

The safety value ``h`` is a function on the floor. It is read at points of the robot's body:
``body_points(x, offsets)`` places body-frame offsets ``o_k = (forward, left)`` [m] at the state
``x`` (``(..., K, 2)``), and their rates are ``pdot_k = a_k(x) + B_k(x) u``
(:meth:`ControlAffine.body_rates`). A model with a heading turns its offsets with it; one without
(the single integrator) only translates them. The learner and the safety filter only ever see the
points, ``a`` and ``B``, so they work unchanged for every model. ``barrier_point`` and
``barrier_rates`` are the same for the model's one default point (``default_offset``): the
position itself, or the unicycle's look-ahead point (the ``casl.model/v1`` convention).

Each model's keyword parameters are a pydantic model (``Params``), so a dataset or model file
with an unknown or malformed parameter is refused with its name, never a ``TypeError``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel

Array = NDArray[np.float64]


class ControlAffine(ABC):
    """``xdot = f(x) + g(x) u`` with bounded inputs; see the module docstring for shapes."""

    name: ClassVar[str]
    state_dim: ClassVar[int]
    control_dim: ClassVar[int]
    Params: ClassVar[type[BaseModel]]  # the keyword parameters of ``__init__``, validated

    def __init__(self, u_min: ArrayLike, u_max: ArrayLike):
        self.u_min = np.asarray(u_min, dtype=float).reshape(self.control_dim)
        self.u_max = np.asarray(u_max, dtype=float).reshape(self.control_dim)
        if np.any(self.u_min > self.u_max):
            raise ValueError(f"{self.name}: u_min must not exceed u_max")

    @abstractmethod
    def f(self, x: ArrayLike) -> Array:
        """Drift ``f(x)``: ``(..., n)``."""

    @abstractmethod
    def g(self, x: ArrayLike) -> Array:
        """Input matrix ``g(x)``: ``(..., n, m)``."""

    @property
    def default_offset(self) -> tuple[float, float]:
        """The one body point of ``barrier_point`` (body frame) [m]."""
        return (0.0, 0.0)

    def body_points(self, x: ArrayLike, offsets: ArrayLike) -> Array:
        """Body-frame ``offsets (K, 2)`` placed at states ``x (..., n)``: ``(..., K, 2)``.

        Without a heading the offsets are only translated."""
        x = np.asarray(x, dtype=float)
        o = np.asarray(offsets, dtype=float).reshape(-1, 2)
        return x[..., None, :2] + o

    def body_rates(self, x: ArrayLike, offsets: ArrayLike) -> tuple[Array, Array]:
        """``(a, B)`` with ``pdot_k = a_k + B_k u`` for each body point: ``(..., K, 2)`` and
        ``(..., K, 2, m)``. Without a heading every point moves with the position."""
        x = np.asarray(x, dtype=float)
        k = np.asarray(offsets, dtype=float).reshape(-1, 2).shape[0]
        a = np.repeat(self.f(x)[..., None, :2], k, axis=-2)
        b = np.repeat(self.g(x)[..., None, :2, :], k, axis=-3)
        return a, b

    def barrier_point(self, x: ArrayLike) -> Array:
        """The body point ``default_offset`` at ``x``: ``(..., 2)``."""
        return self.body_points(x, [self.default_offset])[..., 0, :]

    def barrier_rates(self, x: ArrayLike) -> tuple[Array, Array]:
        """``(a, B)`` with ``pdot = a + B u`` at the default point: ``(..., 2)`` and ``(..., 2, m)``."""
        a, b = self.body_rates(x, [self.default_offset])
        return a[..., 0, :], b[..., 0, :, :]

    def body_velocity(self, x: ArrayLike, u: ArrayLike, offsets: ArrayLike) -> Array:
        """``pdot_k`` of each body point for the control ``u``: ``(..., K, 2)``."""
        a, b = self.body_rates(x, offsets)
        return a + np.einsum("...kpm,...m->...kp", b, np.asarray(u, dtype=float))

    def xdot(self, x: ArrayLike, u: ArrayLike) -> Array:
        """``f(x) + g(x) u``: ``(..., n)``."""
        u = np.asarray(u, dtype=float)
        return self.f(x) + np.einsum("...nm,...m->...n", self.g(x), u)

    def barrier_velocity(self, x: ArrayLike, u: ArrayLike) -> Array:
        """``pdot`` for the control ``u``: ``(..., 2)``."""
        a, b = self.barrier_rates(x)
        return a + np.einsum("...pm,...m->...p", b, np.asarray(u, dtype=float))

    def clip(self, u: ArrayLike) -> Array:
        """``u`` projected onto the input box."""
        return np.clip(np.asarray(u, dtype=float), self.u_min, self.u_max)

    def step(self, x: ArrayLike, u: ArrayLike, dt: float | Array) -> Array:
        """State after ``dt`` seconds with ``u`` held constant (explicit Euler unless overridden);
        ``dt`` may be one step per row of ``x``."""
        x = np.asarray(x, dtype=float)
        return x + np.asarray(dt, dtype=float)[..., None] * self.xdot(x, u)

    def params(self) -> dict[str, Any]:
        """Parameters that rebuild this model with :func:`casl.dynamics.make_dynamics` (all of
        them, defaults included, so equal models have equal parameters)."""
        return {"u_min": self.u_min.tolist(), "u_max": self.u_max.tolist()}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"
