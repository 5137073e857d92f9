"""Control-affine dynamics models: the paper's single integrator and the wheelchair's unicycle."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from casl.dynamics.base import ControlAffine
from casl.dynamics.single_integrator import SingleIntegrator, SingleIntegratorParams
from casl.dynamics.unicycle import CHAIR_ACCEL, HEADING_CONVENTION, Unicycle, UnicycleParams
from casl.errors import first_error

DYNAMICS: dict[str, type[ControlAffine]] = {
    SingleIntegrator.name: SingleIntegrator,
    Unicycle.name: Unicycle,
}


def dynamics_class(name: str) -> type[ControlAffine]:
    try:
        return DYNAMICS[name]
    except KeyError:
        known = ", ".join(sorted(DYNAMICS))
        raise ValueError(f"unknown dynamics {name!r}; expected one of: {known}") from None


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
            raise ValueError(
                f"{name} has no parameter {key!r}; its parameters are: {known}"
            ) from None
        raise ValueError(f"{name} parameter {key!r}: {err.message}") from None
    return checked.model_dump()


def make_dynamics(name: str, **params: Any) -> ControlAffine:
    """The dynamics model called ``name`` (``single_integrator`` or ``unicycle``)."""
    return dynamics_class(name)(**validate_params(name, params))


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
    "same_dynamics",
    "validate_params",
]
