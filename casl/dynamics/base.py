"""The control-affine dynamics contract shared by every model.

A model is ``xdot = f(x) + g(x) u`` with state ``x: (n,)``, control ``u: (m,)`` and box bounds
``u_min <= u <= u_max``. Time is in seconds. Every method also accepts a stack of states ``(k, n)``
(and controls ``(k, m)``) and is vectorised over the leading axis.

The safety value ``h`` is a function of a 2-D *barrier point* ``p = barrier_point(x)``; its rate is
``pdot = a(x) + B(x) u`` (see :meth:`ControlAffine.barrier_rates`). The learner and the safety filter
only ever see ``p``, ``a`` and ``B``, so they work unchanged for every model.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


class ControlAffine(ABC):
    """``xdot = f(x) + g(x) u`` with bounded inputs; see the module docstring for shapes."""

    name: ClassVar[str]
    state_dim: ClassVar[int]
    control_dim: ClassVar[int]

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

    @abstractmethod
    def barrier_point(self, x: ArrayLike) -> Array:
        """The 2-D point ``p(x)`` on which ``h`` is defined: ``(..., 2)``."""

    @abstractmethod
    def barrier_rates(self, x: ArrayLike) -> tuple[Array, Array]:
        """``(a, B)`` with ``pdot = a + B u``: shapes ``(..., 2)`` and ``(..., 2, m)``."""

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

    def params(self) -> dict[str, object]:
        """Parameters that rebuild this model with :func:`casl.dynamics.make_dynamics`."""
        return {"u_min": self.u_min.tolist(), "u_max": self.u_max.tolist()}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"
