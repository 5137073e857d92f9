"""Solving a :class:`~casl.learner.program.SafetyProgram` with Clarabel, named explicitly.

The solver call is wrapped as ``qpsolvers/solvers/clarabel_.py`` wraps it: Clarabel is a Rust
extension, and a panic inside it reaches Python as ``pyo3_runtime.PanicException``, a
``BaseException``, which an ``except Exception`` would let through to end the caller's thread.
Here any failure of the solver itself becomes a :class:`casl.FitError` that says so; a status other
than (almost) solved becomes one that says which.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import clarabel
import numpy as np

from casl.core.errors import FitError
from casl.core.kernel import Array
from casl.learner.program import SafetyProgram

STATUS = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}
ACCEPTED = ("optimal", "optimal_inaccurate")


@dataclass(frozen=True)
class Solution:
    """What Clarabel returned: the variables, status, objective, residuals and the time it took."""

    z: Array
    status: str
    objective: float
    primal_residual: float
    dual_residual: float
    iterations: int
    solve_time: float  # [s]


def clarabel_settings() -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # QDLDL beats the multithreaded default on these small, fairly dense KKT systems.
    settings.direct_solve_method = "qdldl"
    # Refining each step's linear solve bought nothing here: the same solution to 1e-11 and
    # residuals below 1e-8 without it, and a fifth of the solve time back (20-run profiles).
    settings.iterative_refinement_enable = False
    return settings


def solve(program: SafetyProgram) -> Solution:
    """Solve ``program`` with Clarabel (QDLDL); raises :class:`FitError` unless it is solved."""
    t0 = time.perf_counter()
    cones = [clarabel.NonnegativeConeT(program.A.shape[0])]
    try:
        solver = clarabel.DefaultSolver(
            program.P, program.q, program.A, program.b, cones, clarabel_settings()
        )
        result = solver.solve()
    except BaseException as exc:  # a Rust panic is a BaseException (module docstring)
        if isinstance(exc, KeyboardInterrupt | SystemExit):
            raise
        raise FitError(
            f"the Clarabel solver failed inside: {type(exc).__name__}: {exc}", status="solver_error"
        ) from exc
    solve_time = time.perf_counter() - t0
    status = STATUS.get(str(result.status), str(result.status))
    if status not in ACCEPTED:
        raise FitError(_explain(status, program), status=status)
    return Solution(
        z=np.asarray(result.x),
        status=status,
        objective=float(result.obj_val),
        primal_residual=float(result.r_prim),
        dual_residual=float(result.r_dual),
        iterations=int(result.iterations),
        solve_time=solve_time,
    )


def _explain(status: str, program: SafetyProgram) -> str:
    cfg = program.config
    if "Infeasible" in status:
        return (
            f"Clarabel reports the safety program {status}: no h meets the bounds of the successful "
            f"runs together with the barrier condition; check that the rewards are consistent "
            f"(r_f < 0 <= r_b < r_s), or lower gamma_dyn (now {cfg.gamma_dyn:g})"
        )
    return (
        f"Clarabel could not solve the safety program ({status}) with {program.n_theta} centres of "
        f"width {program.sigma:.3g} at spacing {cfg.center_spacing:g} sigma and C = {cfg.C:g}; a "
        "numerical failure, not a fault of the rewards: try a larger center_spacing or sigma"
    )


__all__ = ["ACCEPTED", "Solution", "clarabel_settings", "solve"]
