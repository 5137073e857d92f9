"""Control-affine dynamics models: the paper's single integrator and the wheelchair's unicycle."""

from __future__ import annotations

from typing import Any

from casl.dynamics.base import ControlAffine
from casl.dynamics.single_integrator import SingleIntegrator
from casl.dynamics.unicycle import Unicycle

DYNAMICS: dict[str, type[ControlAffine]] = {
    SingleIntegrator.name: SingleIntegrator,
    Unicycle.name: Unicycle,
}


def make_dynamics(name: str, **params: Any) -> ControlAffine:
    """The dynamics model called ``name`` (``single_integrator`` or ``unicycle``)."""
    try:
        cls = DYNAMICS[name]
    except KeyError:
        known = ", ".join(sorted(DYNAMICS))
        raise ValueError(f"unknown dynamics {name!r}; expected one of: {known}") from None
    return cls(**params)


__all__ = ["DYNAMICS", "ControlAffine", "SingleIntegrator", "Unicycle", "make_dynamics"]
