"""One step of the filter as data: the QP it builds (:class:`FilterProblem`, from
:meth:`casl.SafetyFilter.build`), what it returns (:class:`FilterResult`), and :func:`solve`, the
exact solution of a built problem."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casl.core.kernel import Array
from casl.filter.qp import _solve_rows


@dataclass(frozen=True)
class FilterProblem:
    """One step's QP in numbers: min |u - u_nominal|_W^2 s.t. ``C u >= d``, ``u_min <= u <=
    u_max``."""

    c: Array  # (K, m) one row per barrier point
    d: Array  # (K,)
    u_min: Array  # (m,)
    u_max: Array  # (m,)
    u_nominal: Array  # (m,)
    weights: Array  # (m,)
    h: float  # least h over the barrier points


@dataclass(frozen=True)
class FilterResult:
    """The filtered input and what the filter did."""

    u: Array  # (m,) input to apply
    u_nominal: Array  # (m,) the command it started from
    h: float  # least h over the barrier points
    active: bool  # the barrier constraints changed the (box-clipped) command
    feasible: bool  # some bounded input meets every constraint; False: u violates them least
    violation: float  # max_k max(0, d_k - c_k . u): how far u falls short
    # where the assist held a forward command and turned the chair toward the way out instead
    # (FilterConfig.steer_when_held): "left" or "right"; None: it did not
    steered: str | None = None


def solve(problem: FilterProblem) -> FilterResult:
    """Exact solution of one :class:`FilterProblem` (:mod:`casl.filter.qp`)."""
    u, violation, active, feasible = _solve_rows(
        problem.c,
        problem.d,
        problem.u_min,
        problem.u_max,
        problem.u_nominal,
        (1.0 / problem.weights).tolist(),
        np.sqrt(problem.weights),
    )
    return FilterResult(np.array(u), problem.u_nominal, problem.h, active, feasible, violation)
