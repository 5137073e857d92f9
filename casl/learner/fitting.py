"""``fit``: build the program, solve it, and read the model and the credit assignment off it."""

from __future__ import annotations

from typing import Any

import numpy as np

from casl.demonstrations import Dataset
from casl.learner.config import FitConfig, fit_config_for
from casl.learner.program import SafetyProgram, build_program
from casl.learner.result import CreditAssignment, FitResult
from casl.learner.rows import Barrier, Samples, collect, contacts
from casl.learner.solver import Solution, solve
from casl.model import SafetyModel


def fit(dataset: Dataset, config: FitConfig | None = None) -> FitResult:
    """Fit ``h`` to ``dataset`` and assign the blame of its failures (:mod:`casl.learner.program`).

    Without ``config``, the settings :func:`fit_config_for` chooses for the dataset (its world's,
    else its dynamics' defaults): the same as ``casl fit`` and the app. If some contact comes out
    at ``h >= 0`` (evidence too close for one width), the program is built again with narrow
    centres around those contacts and solved once more."""
    cfg = config if config is not None else fit_config_for(dataset).config
    program = build_program(dataset, cfg)
    result = result_of(program, solve(program), dataset)
    missed = ~result.credit.contacts_blamed
    if np.any(missed) and cfg.fine_width < 1:
        program = build_program(dataset, cfg, refine_at=program.contact_points[missed])
        result = result_of(program, solve(program), dataset)
    return result


def result_of(program: SafetyProgram, solution: Solution, dataset: Dataset) -> FitResult:
    """The :class:`FitResult` of a solved program (the variables ``z = (theta, [bias], xi)``)."""
    z = solution.z
    c = program.n_theta
    bias = program.bias if program.bias is not None else float(z[c])
    cfg = program.config
    model = SafetyModel(
        sigma=program.sigma,
        centers=program.centers,
        theta=z[:c],
        bias=bias,
        dynamics=dataset.dynamics,
        dynamics_params=dataset.dynamics_params,
        widths=program.widths,
        barrier=program.barrier.points,
        info={
            "fit": _fit_info(program, solution),
            "evidence": _evidence(program, dataset),
            **_world_of(dataset),
        },
    )
    slack = z[len(z) - program.n_xi :]
    return FitResult(
        model=model,
        credit=_credit(program, dataset, model, slack),
        config=cfg,
        program=program,
        solution=solution,
    )


def _fit_info(program: SafetyProgram, solution: Solution) -> dict[str, Any]:
    return {
        "config": program.config.model_dump(mode="json"),
        "solver": "clarabel",
        "status": solution.status,
        "objective": solution.objective,
        "timings": {"build_s": program.build_time, "solve_s": solution.solve_time},
        "samples": program.n_samples,
        "centers": program.n_theta,
        "constraints": program.n_constraints,
    }


def _world_of(dataset: Dataset) -> dict[str, str]:
    """``{"world": name}`` of the world the dataset names, which verify and evaluate hold a model
    to; nothing if it names none."""
    named = (dataset.model_extra or {}).get("world")
    return {"world": named} if isinstance(named, str) else {}


def _evidence(program: SafetyProgram, dataset: Dataset) -> dict[str, Any]:
    """Where each failed run started and where it touched something: what the assist is asked
    never to repeat (:mod:`casl.evaluation`'s repeat driver reads it from the model file)."""
    failed = dataset.failures
    return {
        "failures": [
            {
                "id": d.id,
                "start": d.states[0].tolist(),
                "contact": program.contact_points[i].tolist(),
            }
            for i, d in enumerate(failed)
        ]
    }


def _credit(
    program: SafetyProgram, dataset: Dataset, model: SafetyModel, slack: np.ndarray
) -> CreditAssignment:
    point_slack = (
        slack[program.failure_rows.row_of_sample] if len(program.failures) else np.zeros(0)
    )
    return _blame(program.failures, point_slack, dataset, model, program.contact_points)


def credit_of(model: SafetyModel, dataset: Dataset) -> CreditAssignment:
    """The blame ``model`` puts on the failed runs of ``dataset`` (e.g. a stored model, whose
    slack is not known: ``slack`` is NaN)."""
    barrier = Barrier(model.dynamics_model(), model.points)
    failures = collect(dataset, barrier, ("failure",), leading_only=True)
    contact_points, _ = contacts(dataset, barrier)
    return _blame(failures, np.full(len(failures), np.nan), dataset, model, contact_points)


def _blame(
    f: Samples,
    point_slack: np.ndarray,
    dataset: Dataset,
    model: SafetyModel,
    contact_points: np.ndarray,
) -> CreditAssignment:
    ids = tuple(d.id for d in dataset.failures)
    contact_h = model.h(contact_points) if len(contact_points) else np.zeros(0)
    if len(f) == 0:
        empty = np.zeros(0)
        return CreditAssignment(
            ids,
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros((0, 2)),
            empty,
            empty,
            contact_points,
            contact_h,
        )
    h_points = model.h(f.points)
    # One entry per sample: its leading point of least h.
    key = f.run * (int(f.sample.max()) + 1) + f.sample
    order = np.lexsort((h_points, key))
    first = np.ones(len(order), dtype=bool)
    first[1:] = key[order][1:] != key[order][:-1]
    pick = order[first]
    return CreditAssignment(
        demonstration_ids=ids,
        demonstration=f.run[pick],
        sample=f.sample[pick],
        points=f.points[pick],
        slack=point_slack[pick],
        h=h_points[pick],
        contact_points=contact_points,
        contact_h=contact_h,
    )


__all__ = ["credit_of", "fit", "result_of"]
