"""The control-affine dynamics contract shared by every model.

A model is ``xdot = f(x) + g(x) u`` with state ``x: (n,)``, control ``u: (m,)`` and box bounds
``u_min <= u <= u_max``. Time is in seconds. Every method also accepts a stack of states ``(k, n)``
(and controls ``(k, m)``) and is vectorised over the leading axis.

The safety value ``h`` is a function on a space of ``point_dim`` coordinates (the floor for the
wheelchair, ``R^n`` for the n-D single integrator). It is read at the robot's *barrier points*
there: ``body_points(x, offsets)`` places body-frame offsets ``o_k`` at the state ``x`` (``(..., K,
d)``, ``d = point_dim``), and their rates are ``pdot_k = a_k(x) + B_k(x) u``
(:meth:`ControlAffine.body_rates`). A model with a heading turns its offsets with it (the unicycle
overrides both); one without only translates them, from its one barrier point ``p(x)``
(:meth:`ControlAffine.barrier_map`, with Jacobian ``J(x) = dp/dx``: ``a = J f``, ``B = J g``). A
model must say where its barrier point is: the base class has no default and refuses with
:class:`casl.core.errors.InvalidConfig` (no silent ``x[..., :2]``). The learner and the safety
filter only ever see the points, ``a`` and ``B``, so they work unchanged for every model.
``barrier_point`` and ``barrier_rates`` are the same for the model's one default point
(``default_offset``): the position itself, or the unicycle's look-ahead point (the
``casl.model/v1`` convention).

Adding a dynamics (``docs/dynamics.md``): a subclass with ``name``, ``state_dim``, ``control_dim``,
``state_names``, ``control_names``, a pydantic ``Params`` model of its keyword parameters, ``f``,
``g``, ``point_dim`` and ``barrier_map`` / ``barrier_jacobian``, registered in
:data:`casl.core.dynamics.DYNAMICS` (or passed to :func:`casl.register_dynamics`).

Each model's keyword parameters are a pydantic model (``Params``), so a dataset or model file
with an unknown or malformed parameter is refused with its name, never a ``TypeError``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel

from casl.core.errors import InvalidConfig

Array = NDArray[np.float64]


class ControlAffine(ABC):
    """``xdot = f(x) + g(x) u`` with bounded inputs; see the module docstring for shapes."""

    name: ClassVar[str]
    state_dim: int  # n (a class attribute, or per instance for a model of any dimension)
    control_dim: int  # m
    state_names: tuple[str, ...] = ()  # one per state coordinate (docs, CSV columns)
    control_names: tuple[str, ...] = ()  # one per input
    Params: ClassVar[type[BaseModel]]  # the keyword parameters of ``__init__``, validated

    def __init__(self, u_min: ArrayLike, u_max: ArrayLike):
        self.u_min = _bound(self.name, "u_min", u_min, self.control_dim)
        self.u_max = _bound(self.name, "u_max", u_max, self.control_dim)
        if np.any(self.u_min > self.u_max):
            raise InvalidConfig(f"{self.name}: u_min must not exceed u_max")

    @classmethod
    def params_for_states(cls, n: int) -> dict[str, Any]:
        """Default parameters for states of ``n`` columns (a model of any dimension gives its
        bounds for ``n``; others: none, their dimension is fixed)."""
        return {}

    @property
    def point_dim(self) -> int:
        """``d``: coordinates of the space ``h`` lives on (2: the floor)."""
        return 2

    def barrier_map(self, x: ArrayLike) -> Array:
        """The barrier point ``p(x)``: ``(..., d)``. Every model says where it is (module
        docstring)."""
        raise InvalidConfig(
            f"dynamics {self.name!r} declares no barrier point: define barrier_map and "
            "barrier_jacobian (docs/dynamics.md)"
        )

    def barrier_jacobian(self, x: ArrayLike) -> Array:
        """``J(x) = dp/dx``: ``(..., d, n)``."""
        raise InvalidConfig(
            f"dynamics {self.name!r} declares no barrier point: define barrier_map and "
            "barrier_jacobian (docs/dynamics.md)"
        )

    @abstractmethod
    def f(self, x: ArrayLike) -> Array:
        """Drift ``f(x)``: ``(..., n)``."""

    @abstractmethod
    def g(self, x: ArrayLike) -> Array:
        """Input matrix ``g(x)``: ``(..., n, m)``."""

    @property
    def default_offset(self) -> tuple[float, ...]:
        """The one body point of ``barrier_point`` (body frame) [m]: ``p(x)`` itself."""
        return (0.0,) * self.point_dim

    def body_points(self, x: ArrayLike, offsets: ArrayLike) -> Array:
        """Body-frame ``offsets (K, d)`` placed at states ``x (..., n)``: ``(..., K, d)``.

        Without a heading the offsets are only translated from the barrier point ``p(x)``."""
        o = np.asarray(offsets, dtype=float).reshape(-1, self.point_dim)
        return self.barrier_map(x)[..., None, :] + o

    def body_rates(self, x: ArrayLike, offsets: ArrayLike) -> tuple[Array, Array]:
        """``(a, B)`` with ``pdot_k = a_k + B_k u`` for each body point: ``(..., K, d)`` and
        ``(..., K, d, m)``. Without a heading every point moves with ``p``: ``a = J f``,
        ``B = J g``."""
        x = np.asarray(x, dtype=float)
        k = np.asarray(offsets, dtype=float).reshape(-1, self.point_dim).shape[0]
        jac = self.barrier_jacobian(x)
        a = np.einsum("...dn,...n->...d", jac, self.f(x))
        b = np.einsum("...dn,...nm->...dm", jac, self.g(x))
        return np.repeat(a[..., None, :], k, axis=-2), np.repeat(b[..., None, :, :], k, axis=-3)

    def controls_from_states(self, states: ArrayLike, dt: float) -> Array:
        """Controls ``(k, m)`` that explain recorded states ``(k, n)`` sampled every ``dt`` [s]:
        forward differences ``xdot`` (the last sample repeats the one before), and per sample
        the least-squares ``u`` of ``g(x) u = xdot - f(x)``. For runs recorded without their
        controls (:meth:`casl.Dataset.from_arrays`)."""
        x = np.asarray(states, dtype=float)
        xdot = self._state_rates(x, dt)
        return _lstsq(self.g(x), xdot - self.f(x))

    def _state_rates(self, x: Array, dt: float) -> Array:
        """Forward differences of states ``(k, n)`` per second, the last row repeated."""
        d = np.diff(x, axis=0) / dt
        return np.vstack([d, d[-1:]]) if len(d) else np.zeros_like(x)

    def barrier_point(self, x: ArrayLike) -> Array:
        """The body point ``default_offset`` at ``x``: ``(..., d)``."""
        return self.body_points(x, [self.default_offset])[..., 0, :]

    def barrier_rates(self, x: ArrayLike) -> tuple[Array, Array]:
        """``(a, B)`` with ``pdot = a + B u`` at the default point: ``(..., d)`` and ``(..., d,
        m)``."""
        a, b = self.body_rates(x, [self.default_offset])
        return a[..., 0, :], b[..., 0, :, :]

    def body_velocity(self, x: ArrayLike, u: ArrayLike, offsets: ArrayLike) -> Array:
        """``pdot_k`` of each body point for the control ``u``: ``(..., K, d)``."""
        a, b = self.body_rates(x, offsets)
        return a + np.einsum("...kpm,...m->...kp", b, np.asarray(u, dtype=float))

    def xdot(self, x: ArrayLike, u: ArrayLike) -> Array:
        """``f(x) + g(x) u``: ``(..., n)``."""
        u = np.asarray(u, dtype=float)
        return self.f(x) + np.einsum("...nm,...m->...n", self.g(x), u)

    def barrier_velocity(self, x: ArrayLike, u: ArrayLike) -> Array:
        """``pdot`` for the control ``u``: ``(..., d)``."""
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
        """Parameters that rebuild this model with :func:`casl.core.dynamics.make_dynamics` (all of
        them, defaults included, so equal models have equal parameters)."""
        return {"u_min": self.u_min.tolist(), "u_max": self.u_max.tolist()}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"


def _bound(name: str, which: str, value: ArrayLike, m: int) -> Array:
    """An input bound as ``m`` finite floats, or :class:`InvalidConfig` naming it."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidConfig(f"{name}: {which} must be {m} numbers, got {value!r}") from exc
    if arr.size != m:
        raise InvalidConfig(
            f"{name}: {which} must have {m} entries (one per input), got {arr.size}"
        )
    arr = arr.reshape(m)
    if not np.all(np.isfinite(arr)):
        raise InvalidConfig(f"{name}: {which} must be finite numbers, got {arr.tolist()}")
    return arr


def _lstsq(g: Array, rhs: Array) -> Array:
    """Per row the least-squares ``u`` of ``g u = rhs``: ``g (k, n, m)``, ``rhs (k, n)``."""
    return np.einsum("kmn,kn->km", np.linalg.pinv(g), rhs)
