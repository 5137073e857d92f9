"""Control-affine dynamics models: the paper's single integrator and the wheelchair's unicycle."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from casl.core.dynamics.base import ControlAffine
from casl.core.dynamics.single_integrator import SingleIntegrator, SingleIntegratorParams
from casl.core.dynamics.unicycle import CHAIR_ACCEL, HEADING_CONVENTION, Unicycle, UnicycleParams
from casl.core.errors import InvalidConfig, first_error

DYNAMICS: dict[str, type[ControlAffine]] = {
    SingleIntegrator.name: SingleIntegrator,
    Unicycle.name: Unicycle,
}


def register_dynamics(cls: type[ControlAffine]) -> type[ControlAffine]:
    """Make dynamics ``cls`` known by its ``name`` to datasets, model files and the learner
    (``docs/dynamics.md``); usable as a class decorator."""
    if not isinstance(cls, type) or not issubclass(cls, ControlAffine):
        raise InvalidConfig(f"{cls!r} is not a casl.ControlAffine subclass")
    DYNAMICS[cls.name] = cls
    return cls


def dynamics_class(name: str) -> type[ControlAffine]:
    try:
        return DYNAMICS[name]
    except KeyError:
        known = ", ".join(sorted(DYNAMICS))
        raise InvalidConfig(f"unknown dynamics {name!r}; expected one of: {known}") from None


def validate_params(name: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """``params`` checked against the ``Params`` model of dynamics ``name``, defaults filled in;
    a ``ValueError`` naming the parameter otherwise (unknown keys included)."""
    cls = dynamics_class(name)
    try:
        checked = cls.Params.model_validate(dict(params))
    except ValidationError as exc:
        err = first_error(exc)
        key = err.where or "dynamics_params"
        if err.kind == "extra_forbidden":
            known = ", ".join(cls.Params.model_fields)
            raise InvalidConfig(
                f"{name} has no parameter {key!r}; its parameters are: {known}"
            ) from None
        raise InvalidConfig(f"{name} parameter {key!r}: {err.message}") from None
    return checked.model_dump()


def make_dynamics(name: str, *, state_dim: int | None = None, **params: Any) -> ControlAffine:
    """The dynamics model called ``name`` (``single_integrator``, ``unicycle`` or one
    registered); ``state_dim``: the runs' state columns, which give a model of any dimension
    (the single integrator) its default bounds when ``params`` give none."""
    cls = dynamics_class(name)
    if state_dim is not None:
        params = {**cls.params_for_states(state_dim), **params}
    return cls(**validate_params(name, params))


def same_dynamics(a: ControlAffine, b: ControlAffine) -> bool:
    """Whether two models are the same dynamics with the same parameters (defaults filled in)."""
    return a.name == b.name and a.params() == b.params()


__all__ = [
    "CHAIR_ACCEL",
    "DYNAMICS",
    "HEADING_CONVENTION",
    "ControlAffine",
    "SingleIntegrator",
    "SingleIntegratorParams",
    "Unicycle",
    "UnicycleParams",
    "dynamics_class",
    "make_dynamics",
    "register_dynamics",
    "same_dynamics",
    "validate_params",
]
