"""CASL: Credit Assignment Safety Learning.

Learn a safety value function ``h(x)`` (``h >= 0`` safe) from a person's own demonstrations,
failed ones included, assign the blame of each failure to the samples that caused it, and keep the
person out of ``{h < 0}`` with a real-time control-barrier safety filter.

    >>> import casl
    >>> dataset = casl.paper_dataset(seed=0)
    >>> result = casl.fit(dataset, casl.FitConfig())
    >>> result.model.h([[0.5, 0.4]])[0] < 0   # the obstacle's centre, never visited
    True

The public names load lazily (:data:`_LAZY`, read by the module's ``__getattr__``): ``import casl``
imports no submodule, and each name imports its own module on first use, so that a script that
only filters never loads the modelling layer (cvxpy) and ``import casl`` takes milliseconds.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from typing import Any

from casl import _moved

__version__ = "0.1.0"

# name -> the module that defines it; one line per public name (add yours where it sorts)
_LAZY: dict[str, str] = {
    "Dataset": "casl.data.demonstrations",
    "Demonstration": "casl.data.demonstrations",
    "load_dataset": "casl.data.demonstrations",
    "scripted_dataset": "casl.simulation.drivers",
    "scripted_runs": "casl.simulation.drivers",
    "ControlAffine": "casl.core.dynamics",
    "SingleIntegrator": "casl.core.dynamics",
    "Unicycle": "casl.core.dynamics",
    "make_dynamics": "casl.core.dynamics",
    "register_dynamics": "casl.core.dynamics",
    "BackendUnavailable": "casl.core.errors",
    "CaslError": "casl.core.errors",
    "FitError": "casl.core.errors",
    "InvalidConfig": "casl.core.errors",
    "InvalidDemonstration": "casl.core.errors",
    "InvalidFile": "casl.core.errors",
    "InvalidModel": "casl.core.errors",
    "InvalidProfileName": "casl.core.errors",
    "InvalidWorld": "casl.core.errors",
    "NoSuggestion": "casl.core.errors",
    "PinRequired": "casl.core.errors",
    "ProfileExists": "casl.core.errors",
    "ProfileLocked": "casl.core.errors",
    "ProfileNotFound": "casl.core.errors",
    "RunNotFound": "casl.core.errors",
    "SessionNotFound": "casl.core.errors",
    "SimulationDone": "casl.core.errors",
    "StorageError": "casl.core.errors",
    "WorldMismatch": "casl.core.errors",
    "WrongPin": "casl.core.errors",
    "FilterConfig": "casl.filter",
    "FilterResult": "casl.filter",
    "SafetyFilter": "casl.filter",
    "CreditAssignment": "casl.learner",
    "FitConfig": "casl.learner",
    "FitResult": "casl.learner",
    "credit_of": "casl.learner",
    "fit": "casl.learner",
    "fit_config_for": "casl.learner",
    "MarginModel": "casl.core.margin_model",
    "load_model": "casl.core.margin_model",
    "SafetyModel": "casl.core.model",
    "RewardConfig": "casl.data.rewards",
    "RunReward": "casl.data.rewards",
    "clearance_reward": "casl.data.rewards",
    "ranking_rewards": "casl.data.rewards",
    "rating_rewards": "casl.data.rewards",
    "rewards_from_ratings": "casl.data.rewards",
    "PaperScenario": "casl.simulation.scenarios",
    "paper_dataset": "casl.simulation.scenarios",
    "ArmScenario": "casl.simulation.scenarios",
    "arm_dataset": "casl.simulation.scenarios",
    "Simulator": "casl.simulation.sim",
    "StepResult": "casl.simulation.sim",
    "WheelchairConfig": "casl.simulation.sim",
    "ProfileInfo": "casl.storage",
    "ProfileStore": "casl.storage",
    "Store": "casl.storage",
    "StoredModel": "casl.storage",
    "StoredRun": "casl.storage",
    "default_db_path": "casl.storage",
    "Region": "casl.active.suggest",
    "Suggestion": "casl.active.suggest",
    "suggest": "casl.active.suggest",
    "Uncertainty": "casl.active.uncertainty",
    "uncertainty": "casl.active.uncertainty",
    "uncertainty_of": "casl.active.uncertainty",
    "Margins": "casl.assessment.verification",
    "Verification": "casl.assessment.verification",
    "VerifyConfig": "casl.assessment.verification",
    "margins": "casl.assessment.verification",
    "verify": "casl.assessment.verification",
    "Pose": "casl.data.world",
    "World": "casl.data.world",
    "list_worlds": "casl.data.world",
}

__all__ = sorted([*_LAZY, "__version__"])


def __getattr__(name: str) -> Any:
    """Import the module of a public name on first use (and keep the name here)."""
    module = _LAZY.get(name)
    if module is None:  # a submodule read as an attribute (``casl.learner.fit``) loads too
        if name.startswith("__") or importlib.util.find_spec(f"{__name__}.{name}") is None:
            raise AttributeError(f"module 'casl' has no attribute {name!r}")
        return importlib.import_module(f"{__name__}.{name}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


class _Package(types.ModuleType):
    """``casl`` itself. A submodule named as one of its public names (``casl.suggest``,
    ``casl.uncertainty``) is set on the package by the import system when it loads; the public
    name stays the function, as it was when this module imported them all."""

    def __setattr__(self, name: str, value: Any) -> None:
        if (
            isinstance(value, types.ModuleType)
            and _LAZY.get(name) == value.__name__
            and hasattr(value, name)
        ):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
_moved.install()  # the paths casl had before its layers (casl.kernel, casl.sim, ...)
