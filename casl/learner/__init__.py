"""The paper's safety program: fit ``h`` and assign the blame of each failed run to its samples.

Split as ``qpsolvers`` splits its own: :mod:`~casl.learner.config` (the options and the rule
that chooses them), :mod:`~casl.learner.rows` (runs to barrier points and merged rows),
:mod:`~casl.learner.program` (the program, stating its maths), :mod:`~casl.learner.solver` (the
Clarabel call), :mod:`~casl.learner.result` (model, credit, timings, residuals), and
:mod:`~casl.learner.cvxpy_form` (the same program as a cvxpy problem, to extend).
"""

from typing import Any

from casl.learner.config import DYNAMICS_DEFAULTS, ChosenConfig, FitConfig, fit_config_for
from casl.learner.fitting import credit_of, fit, result_of
from casl.learner.program import SafetyProgram, build_program
from casl.learner.result import CreditAssignment, FitResult
from casl.learner.solver import Solution, solve

_CVXPY = ("CvxpyProgram", "cvxpy_program")  # cvxpy takes about a second to import: on first use


def __getattr__(name: str) -> Any:
    """``cvxpy_program`` and ``CvxpyProgram`` import cvxpy when first asked for, so a fit
    (Clarabel directly) does not wait for it."""
    if name in _CVXPY:
        from casl.learner import cvxpy_form

        return getattr(cvxpy_form, name)
    raise AttributeError(f"module 'casl.learner' has no attribute {name!r}")


__all__ = [
    "DYNAMICS_DEFAULTS",
    "ChosenConfig",
    "CreditAssignment",
    "CvxpyProgram",
    "FitConfig",
    "FitResult",
    "SafetyProgram",
    "Solution",
    "build_program",
    "credit_of",
    "cvxpy_program",
    "fit",
    "fit_config_for",
    "result_of",
    "solve",
]
