"""``fit``: build the program, solve it, and read the model and the credit assignment off it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from casl.core.margin_model import MarginModel
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.data.world import World
from casl.learner.config import FitConfig, fit_config_for
from casl.learner.margins import MarginProgram, build_margin_program, combine, run_world
from casl.learner.program import SafetyProgram, build_program
from casl.learner.result import CreditAssignment, FitResult
from casl.learner.rows import Barrier, Samples, collect, contacts
from casl.learner.solver import Solution, solve


def fit(
    dataset: Dataset | Sequence[Dataset],
    config: FitConfig | None = None,
    *,
    worlds: Mapping[str, World] | Sequence[World] | None = None,
) -> FitResult:
    """Fit ``h`` to ``dataset`` and assign the blame of its failures (:mod:`casl.learner.program`).

    Without ``config``, the settings :func:`fit_config_for` chooses for the dataset (its world's,
    else its dynamics' defaults): the same as ``casl fit`` and the app. If some contact comes out
    at ``h >= 0`` (evidence too close for one width), the program is built again with narrow
    centres around those contacts and solved once more.

    With ``space="margins"`` (:mod:`casl.learner.margins`), ``h`` is learned over the clearance
    at the chair's rim, each run read in the world it names (bundled, or given in ``worlds``);
    ``dataset`` may then be several datasets, e.g. one per world."""
    if not isinstance(dataset, Dataset):
        dataset = combine(list(dataset))
    cfg = config if config is not None else fit_config_for(dataset).config
    if cfg.space == "margins":
        return fit_margins(dataset, cfg, worlds=worlds)
    program = build_program(dataset, cfg)
    solution = solve(program)
    result = result_of(program, solution, dataset)
    missed = ~result.credit.contacts_blamed
    if np.any(missed) and cfg.fine_width < 1:
        again = build_program(dataset, cfg, refine_at=program.contact_points[missed])
        second = solve(again)
        # the timings are the whole fit's: both builds and both solves
        again = replace(again, build_time=program.build_time + again.build_time)
        second = replace(second, solve_time=solution.solve_time + second.solve_time)
        result = result_of(again, second, dataset, solves=2)
    return result


def fit_margins(
    dataset: Dataset,
    config: FitConfig,
    *,
    worlds: Mapping[str, World] | Sequence[World] | None = None,
) -> FitResult:
    """The margins fit (:mod:`casl.learner.margins`): a
    :class:`casl.core.margin_model.MarginModel`."""
    program = build_margin_program(dataset, config, worlds=worlds)
    solution = solve(program)  # type: ignore[arg-type]
    z = solution.z
    c = program.n_theta
    bias = program.bias if program.bias is not None else float(z[c])
    fit_info = _fit_info(program, solution)  # type: ignore[arg-type]
    fit_info["worlds"] = list(program.world_names)
    model = MarginModel(
        centers=program.centers,
        theta=z[:c],
        width=program.width,
        bias=bias,
        low=program.low,
        cap=program.cap,
        dynamics=dataset.dynamics,
        dynamics_params=dataset.dynamics_params,
        barrier=program.barrier.points,
        worlds=program.world_names,
        floor_width=config.floor_width,
        info={"fit": fit_info, "evidence": _evidence(program, dataset, program.world_names)},
    )
    if config.margin_residual:
        residuals = {
            name: _residual(dataset, model, world, config)
            for name, world in zip(program.world_names, program.worlds, strict=True)
        }
        model = replace(model, residuals={n: r for n, r in residuals.items() if r is not None})
    slack = z[len(z) - program.n_xi :]
    point_slack = (
        slack[program.failure_rows.row_of_sample] if len(program.failures) else np.zeros(0)
    )
    credit = _margin_blame(program, dataset, model, point_slack)
    return FitResult(model=model, credit=credit, config=config, program=program, solution=solution)


def _residual(
    dataset: Dataset, margins: MarginModel, world: World, config: FitConfig
) -> SafetyModel | None:
    """The positional residual ``h_p`` on ``world``'s floor (``FitConfig.margin_residual``): the
    paper's floor program on the runs driven there, every bound less what the margins already
    give there, with ``h_p = 0`` away from them (bias 0, no frontier) and no barrier condition.
    Only the failures the margins cannot explain go in, those whose contact they call safe
    (``h_m >= 0``: nothing near, a spot that felt unsafe); a crash into a wall is the margins'
    to explain, and its approach, exonerated there, would otherwise be blamed again on the floor
    it crossed, which is the map of driven floor the margins replace. ``None``: no failure
    there that the margins cannot explain (``h_p = 0``)."""
    here = [d for d in dataset.demonstrations if run_world(d, dataset) == world.name]
    barrier = Barrier.of(dataset, config)
    unexplained = [
        d
        for d in here
        if d.label == "failure" and margins.h(world, barrier.contact(d)[None])[0] >= 0.0
    ]
    if not unexplained:
        return None
    runs = [d for d in here if d.label != "failure"] + unexplained
    sub = dataset.model_copy(update={"demonstrations": runs})
    overrides = {"space": "floor", "unexplored": "optimistic", "dynamics_on": "none"}
    cfg = fit_config_for(sub, world=world, overrides=overrides).config
    program = build_program(sub, cfg, offset=lambda p: margins.h(world, p))
    solution = solve(program)
    c = program.n_theta
    return SafetyModel(
        sigma=program.sigma,
        centers=program.centers,
        theta=solution.z[:c],
        bias=0.0,
        dynamics=dataset.dynamics,
        dynamics_params=program.barrier.dynamics.params(),
        widths=program.widths,
        barrier=program.barrier.points,
        info={"residual_of": "margins", "world": world.name},
    )


def _margin_blame(
    program: MarginProgram, dataset: Dataset, model: MarginModel, point_slack: np.ndarray
) -> CreditAssignment:
    """The blame of each failure sample: ``h`` at its leading rim, in its own world."""
    f = program.failures
    names = program.world_names
    h_points = _h_in_worlds(model, program.worlds, program.failure_world, f.points)
    contact_h = _h_in_worlds(model, program.worlds, program.contact_world, program.contact_points)
    run_worlds = tuple(names[int(w)] for w in program.contact_world)
    return _pick_least(
        f, h_points, point_slack, dataset, program.contact_points, contact_h, run_worlds
    )


def _h_in_worlds(
    model: MarginModel, worlds: Sequence[World], world: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """``h`` at floor points ``(k, 2)``, each in the world ``worlds[world[i]]`` it lies in."""
    out = np.zeros(len(points))
    for w in np.unique(world).tolist():
        m = world == w
        out[m] = model.h(worlds[w], points[m])
    return out


def result_of(
    program: SafetyProgram, solution: Solution, dataset: Dataset, *, solves: int = 1
) -> FitResult:
    """The :class:`FitResult` of a solved program (the variables ``z = (theta, [bias], xi)``);
    ``solves``: how many programs the fit solved (2 with the narrow-centre refit), in the
    model file's ``fit``. Failed runs whose contact still ends at ``h >= 0`` are listed there
    (``contacts_missed``) as in :attr:`FitResult.contacts_missed`."""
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
        dynamics_params=program.barrier.dynamics.params(),
        widths=program.widths,
        barrier=program.barrier.points,
        info={
            "fit": _fit_info(program, solution),
            "evidence": _evidence(program, dataset),
            **_world_of(dataset),
        },
    )
    slack = z[len(z) - program.n_xi :]
    result = FitResult(
        model=model,
        credit=_credit(program, dataset, model, slack),
        config=cfg,
        program=program,
        solution=solution,
    )
    model.info["fit"]["solves"] = solves
    model.info["fit"]["contacts_missed"] = list(result.contacts_missed)
    return result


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


def _evidence(
    program: SafetyProgram | MarginProgram,
    dataset: Dataset,
    world_names: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """Where each failed run started and where it touched something: what the assist is asked
    never to repeat (:mod:`casl.assessment.evaluation`'s repeat driver reads it from the model
    file); with ``world_names`` (a margins fit) the world of each, so a floor drawn of it aims at
    its own."""
    failed = dataset.failures
    out = []
    for i, d in enumerate(failed):
        entry: dict[str, Any] = {"id": d.id}
        if world_names is not None:
            entry["world"] = world_names[int(program.contact_world[i])]  # type: ignore[union-attr]
        entry["start"] = d.states[0].tolist()
        entry["contact"] = program.contact_points[i].tolist()
        out.append(entry)
    return {"failures": out}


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
    contact_h = model.h(contact_points) if len(contact_points) else np.zeros(0)
    h_points = model.h(f.points) if len(f) else np.zeros(0)
    return _pick_least(f, h_points, point_slack, dataset, contact_points, contact_h, ())


def _pick_least(
    f: Samples,
    h_points: np.ndarray,
    point_slack: np.ndarray,
    dataset: Dataset,
    contact_points: np.ndarray,
    contact_h: np.ndarray,
    run_worlds: tuple[str | None, ...],
) -> CreditAssignment:
    """One entry per failure sample: its leading point of least ``h``."""
    ids = tuple(d.id for d in dataset.failures)
    if len(f) == 0:
        empty = np.zeros(0)
        return CreditAssignment(
            ids,
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros((0, f.points.shape[1])),
            empty,
            empty,
            contact_points,
            contact_h,
            run_worlds,
        )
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
        worlds=run_worlds,
    )


__all__ = ["credit_of", "fit", "fit_margins", "result_of"]
