"""Solving a :class:`~casl.learner.program.SafetyProgram` with Clarabel, named explicitly.

The solver call is wrapped as ``qpsolvers/solvers/clarabel_.py`` wraps it: Clarabel is a Rust
extension, and a panic inside it reaches Python as ``pyo3_runtime.PanicException``, a
``BaseException``, which an ``except Exception`` would let through to end the caller's thread.
Here any failure of the solver itself becomes a :class:`casl.FitError` that says so; a status other
than (almost) solved becomes one that says which.

**Kept solvers.** A fifth to a third of a solve is Clarabel's setup: the KKT matrix, its
fill-reducing ordering and symbolic factorisation, all fixed by the *sparsity pattern* of ``P``
and ``A``. A refit after a re-rating changes rewards (``b``), not which rows and centres there
are (unless the run crosses the too-close threshold, which adds or drops its barrier-condition
rows), so the pattern repeats. :func:`solve` keeps the last ``FitConfig.solver_reuse`` solvers by
pattern (none by default, so that a fit depends on its input alone; the app's solver process
keeps two, ``casl.learner.config.SERVICE_DEFAULTS``) and hands a program of the same pattern to
one of them with its new values (``DefaultSolver.update``), skipping the setup: paper 0.37 ->
0.26 s, cluttered 0.86 -> 0.69 s of CPU, with ``h`` on the floor within 2e-8 of a new solver's
(the solver's own tolerance moves it by 3e-5: 1e-8 against 1e-9). A program of another pattern
(a new run, other centres) gets a new solver.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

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
    reused: bool = False  # a kept solver of the same sparsity pattern did it (module docstring)


def clarabel_settings() -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # QDLDL beats the multithreaded default on these small, fairly dense KKT systems.
    settings.direct_solve_method = "qdldl"
    # Refining each step's linear solve bought nothing here: the same solution to 1e-11 and
    # residuals below 1e-8 without it, and a fifth of the solve time back (20-run profiles).
    settings.iterative_refinement_enable = False
    return settings


@dataclass
class _Kept:
    """A solver kept after a solve, with the sparsity pattern of the program it holds."""

    pattern: tuple[np.ndarray, ...]
    solver: clarabel.DefaultSolver


_KEPT: list[_Kept] = []  # newest last; any thread's fits share them, one solve per solver at a time
_KEPT_LOCK = threading.Lock()


def _pattern(program: SafetyProgram) -> tuple[np.ndarray, ...]:
    P, A = program.P, program.A
    return (np.array(P.shape + A.shape), P.indptr, P.indices, A.indptr, A.indices)


def _take(pattern: tuple[np.ndarray, ...]) -> clarabel.DefaultSolver | None:
    """A kept solver of exactly ``pattern``, taken out (so no other thread uses it meanwhile)."""
    with _KEPT_LOCK:
        for i, kept in enumerate(_KEPT):
            if all(np.array_equal(a, b) for a, b in zip(kept.pattern, pattern, strict=True)):
                return _KEPT.pop(i).solver
    return None


def _keep(pattern: tuple[np.ndarray, ...], solver: clarabel.DefaultSolver, most: int) -> None:
    with _KEPT_LOCK:
        _KEPT.append(_Kept(tuple(np.array(a, copy=True) for a in pattern), solver))
        del _KEPT[: max(0, len(_KEPT) - most)]


def forget_solvers() -> None:
    """Drop every kept solver (module docstring): the next solve sets up a new one."""
    with _KEPT_LOCK:
        _KEPT.clear()


def solve(program: SafetyProgram) -> Solution:
    """Solve ``program`` with Clarabel (QDLDL); raises :class:`FitError` unless it is solved. A
    solver kept from a program of the same sparsity pattern solves it if there is one
    (``FitConfig.solver_reuse``, module docstring); should that one fail, a new solver tries."""
    t0 = time.perf_counter()
    most = int(getattr(program.config, "solver_reuse", 0))
    pattern = _pattern(program) if most > 0 else ()
    kept = _take(pattern) if most > 0 else None
    if kept is not None:
        try:
            solver, result = _solved(program, kept)
        except FitError:
            kept = None
        else:
            if STATUS.get(str(result.status)) not in ACCEPTED:
                kept = None
    if kept is None:
        solver, result = _solved(program, None)
    status = STATUS.get(str(result.status), str(result.status))
    if status not in ACCEPTED:
        raise FitError(_explain(status, program), status=status)
    if most > 0:
        _keep(pattern, solver, most)
    return Solution(
        z=np.asarray(result.x),
        status=status,
        objective=float(result.obj_val),
        primal_residual=float(result.r_prim),
        dual_residual=float(result.r_dual),
        iterations=int(result.iterations),
        solve_time=time.perf_counter() - t0,
        reused=kept is not None,
    )


def _solved(
    program: SafetyProgram, kept: clarabel.DefaultSolver | None
) -> tuple[clarabel.DefaultSolver, Any]:
    """Clarabel's result for ``program``: by ``kept`` given the new values, else a new solver."""
    try:
        if kept is None:
            cones = [clarabel.NonnegativeConeT(program.A.shape[0])]
            solver = clarabel.DefaultSolver(
                program.P, program.q, program.A, program.b, cones, clarabel_settings()
            )
        else:
            solver = kept
            solver.update(P=program.P, q=program.q, A=program.A, b=program.b)
        return solver, solver.solve()
    except BaseException as exc:  # a Rust panic is a BaseException (module docstring)
        if isinstance(exc, KeyboardInterrupt | SystemExit):
            raise
        raise FitError(
            f"the Clarabel solver failed inside: {type(exc).__name__}: {exc}", status="solver_error"
        ) from exc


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


__all__ = ["ACCEPTED", "Solution", "clarabel_settings", "forget_solvers", "solve"]
