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

__version__ = "0.1.0"

# name -> the module that defines it; one line per public name (add yours where it sorts)
_LAZY: dict[str, str] = {
    "Dataset": "casl.demonstrations",
    "Demonstration": "casl.demonstrations",
    "load_dataset": "casl.demonstrations",
    "scripted_dataset": "casl.drivers",
    "scripted_runs": "casl.drivers",
    "ControlAffine": "casl.dynamics",
    "SingleIntegrator": "casl.dynamics",
    "Unicycle": "casl.dynamics",
    "make_dynamics": "casl.dynamics",
    "register_dynamics": "casl.dynamics",
    "BackendUnavailable": "casl.errors",
    "CaslError": "casl.errors",
    "FitError": "casl.errors",
    "InvalidConfig": "casl.errors",
    "InvalidDemonstration": "casl.errors",
    "InvalidFile": "casl.errors",
    "InvalidModel": "casl.errors",
    "InvalidProfileName": "casl.errors",
    "InvalidWorld": "casl.errors",
    "NoSuggestion": "casl.errors",
    "PinRequired": "casl.errors",
    "ProfileExists": "casl.errors",
    "ProfileLocked": "casl.errors",
    "ProfileNotFound": "casl.errors",
    "RunNotFound": "casl.errors",
    "SessionNotFound": "casl.errors",
    "SimulationDone": "casl.errors",
    "StorageError": "casl.errors",
    "WorldMismatch": "casl.errors",
    "WrongPin": "casl.errors",
    "FilterConfig": "casl.filter",
    "FilterResult": "casl.filter",
    "SafetyFilter": "casl.filter",
    "CreditAssignment": "casl.learner",
    "FitConfig": "casl.learner",
    "FitResult": "casl.learner",
    "credit_of": "casl.learner",
    "fit": "casl.learner",
    "fit_config_for": "casl.learner",
    "MarginModel": "casl.margin_model",
    "load_model": "casl.margin_model",
    "SafetyModel": "casl.model",
    "RewardConfig": "casl.rewards",
    "RunReward": "casl.rewards",
    "clearance_reward": "casl.rewards",
    "ranking_rewards": "casl.rewards",
    "rating_rewards": "casl.rewards",
    "rewards_from_ratings": "casl.rewards",
    "PaperScenario": "casl.scenarios",
    "paper_dataset": "casl.scenarios",
    "ArmScenario": "casl.scenarios",
    "arm_dataset": "casl.scenarios",
    "Simulator": "casl.sim",
    "StepResult": "casl.sim",
    "WheelchairConfig": "casl.sim",
    "ProfileInfo": "casl.storage",
    "ProfileStore": "casl.storage",
    "Store": "casl.storage",
    "StoredModel": "casl.storage",
    "StoredRun": "casl.storage",
    "default_db_path": "casl.storage",
    "Region": "casl.suggest",
    "Suggestion": "casl.suggest",
    "suggest": "casl.suggest",
    "Uncertainty": "casl.uncertainty",
    "uncertainty": "casl.uncertainty",
    "uncertainty_of": "casl.uncertainty",
    "Margins": "casl.verification",
    "Verification": "casl.verification",
    "VerifyConfig": "casl.verification",
    "margins": "casl.verification",
    "verify": "casl.verification",
    "Pose": "casl.world",
    "World": "casl.world",
    "list_worlds": "casl.world",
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
