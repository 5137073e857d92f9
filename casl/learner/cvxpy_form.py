"""The safety program as a cvxpy problem, for researchers who add their own terms.

:func:`cvxpy_program` states the same program as :func:`casl.learner.build_program` (the same
rows, centres and weights) with named cvxpy variables, so constraints and objectives can be
added before solving with any cvxpy solver::

    prog = casl.learner.cvxpy_program(dataset, casl.FitConfig())
    prog.constraints.append(prog.h([[4.0, 3.2]]) <= -1.0)   # "never near the sofa"
    result = prog.solve(solver="CLARABEL")                   # a casl FitResult

The direct Clarabel path (:func:`casl.fit`) stays the fast default: going through cvxpy costs
its canonicalisation on every fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike

from casl.core.errors import FitError
from casl.core.kernel import Array, rbf_features
from casl.data.demonstrations import Dataset
from casl.learner.config import FitConfig
from casl.learner.program import SafetyProgram, build_program
from casl.learner.result import FitResult
from casl.learner.solver import ACCEPTED, Solution


@dataclass
class CvxpyProgram:
    """The program's variables, objective and constraints in cvxpy, and the program they state.

    ``theta`` (centres' weights), ``bias`` (a variable, or the fixed number), ``xi`` (the slack of
    every merged failure row, then every contact, then every frontier point). Edit ``objective`` and
    ``constraints``, then :meth:`solve`."""

    program: SafetyProgram
    dataset: Dataset
    theta: cp.Variable
    bias: cp.Variable | float
    xi: cp.Variable
    objective: cp.Expression
    constraints: list[cp.Constraint] = field(default_factory=list)

    def h(self, points: ArrayLike) -> cp.Expression:
        """``h`` at floor points ``(k, 2)`` as a cvxpy expression (affine in the variables)."""
        p = self.program
        return (
            rbf_features(np.atleast_2d(np.asarray(points, dtype=float)), p.centers, p.widths)
            @ self.theta
            + self.bias
        )

    def problem(self) -> cp.Problem:
        return cp.Problem(cp.Minimize(self.objective), self.constraints)

    def solve(self, solver: str = cp.CLARABEL, **options: Any) -> FitResult:
        """Solve with ``solver`` (named explicitly) and return the fit as :func:`casl.fit` would."""
        from casl.learner.fitting import result_of  # fitting imports this module's package

        problem = self.problem()
        try:
            problem.solve(solver=solver, **options)
        except cp.error.SolverError as exc:
            raise FitError(f"cvxpy's {solver} failed: {exc}", status="solver_error") from exc
        status = str(problem.status)
        if status not in ACCEPTED:
            raise FitError(f"cvxpy's {solver} reports the safety program {status}", status=status)
        bias = [] if isinstance(self.bias, float) else [float(np.asarray(self.bias.value))]
        z = np.concatenate(
            [np.asarray(self.theta.value), bias, np.asarray(self.xi.value).reshape(-1)]
        )
        stats = problem.solver_stats
        solution = Solution(
            z=z,
            status=status,
            objective=float(problem.value),
            primal_residual=float("nan"),
            dual_residual=float("nan"),
            iterations=int(stats.num_iters or 0) if stats is not None else 0,
            solve_time=float(stats.solve_time or 0.0) if stats is not None else 0.0,
        )
        return result_of(self.program, solution, self.dataset)


def cvxpy_program(dataset: Dataset, config: FitConfig | None = None) -> CvxpyProgram:
    """The program of :func:`casl.learner.build_program` for ``dataset`` as a
    :class:`CvxpyProgram`."""
    p = build_program(dataset, config or FitConfig())
    cfg = p.config
    theta = cp.Variable(p.n_theta, name="theta")
    bias: cp.Variable | float = cp.Variable(name="bias") if p.bias is None else float(p.bias)
    xi = cp.Variable(p.n_xi, nonneg=True, name="xi")
    m = len(p.failure_rows)
    gram: Array = p.P.toarray()[: p.n_theta, : p.n_theta] / 2.0
    gram = np.triu(gram) + np.triu(gram, 1).T
    weights = p.q[len(p.q) - p.n_xi :]
    objective = cp.quad_form(theta, cp.psd_wrap(gram)) + weights @ xi

    def h_at(points: Array) -> cp.Expression:
        return rbf_features(points, p.centers, p.widths) @ theta + bias

    lie_rows = p.dynamics_rows
    from casl.core.kernel import rbf_directional  # the barrier condition's rows

    lie = rbf_directional(lie_rows.points, lie_rows.velocity, p.centers, p.widths) @ theta
    constraints = []
    if len(p.lower):
        constraints.append(h_at(p.lower.points) >= p.lower.reward)
    if len(lie_rows):
        constraints.append(lie + cfg.alpha * h_at(lie_rows.points) >= cfg.gamma_dyn)
    if m:
        constraints.append(h_at(p.failure_rows.points) <= p.failure_rows.reward + xi[:m])
    f = len(p.contact_points)
    if f:
        constraints.append(h_at(p.contact_points) <= p.contact_rewards + xi[m : m + f])
    if len(p.frontier_points):
        constraints.append(h_at(p.frontier_points) <= -cfg.unexplored_margin + xi[m + f :])
    return CvxpyProgram(p, dataset, theta, bias, xi, objective, constraints)


__all__ = ["CvxpyProgram", "cvxpy_program"]
