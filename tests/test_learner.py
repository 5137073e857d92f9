"""The safety program: what it learns on the paper scenario, and how it treats odd datasets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import casl
import casl.learner.fitting
import casl.learner.solver
from casl.assessment.metrics import evaluate_fit
from casl.core.errors import FitError, InvalidDemonstration
from casl.core.kernel import lattice_centers
from casl.learner import build_program
from casl.learner.program import frontier
from casl.learner.rows import Samples

SCENARIO = casl.PaperScenario()


def _metrics(result, dataset):
    return evaluate_fit(result, dataset, SCENARIO.clearance, bounds=SCENARIO.bounds)


def test_negative_inside_obstacle_that_no_run_entered(paper_fit, paper_data):
    m = _metrics(paper_fit, paper_data)
    assert m["obstacle_covered"] >= 0.8
    assert m["iou"] >= 0.5
    assert m["free_near_data_unsafe"] <= 0.05
    assert paper_fit.model.h(np.array([SCENARIO.obstacle_center]))[0] < 0


def test_every_contact_is_blamed_and_safe_runs_stay_safe(paper_fit, paper_data):
    m = _metrics(paper_fit, paper_data)
    assert m["contacts_blamed"] == 1.0
    assert m["success_samples_safe"] >= 0.99
    assert m["near_obstacle_blamed"] >= 0.9


def test_failure_samples_on_safe_paths_far_from_obstacle_are_exonerated(paper_fit, paper_data):
    assert _metrics(paper_fit, paper_data)["on_safe_path_exonerated"] >= 0.9
    credit = paper_fit.credit
    first_samples = credit.sample == 0  # where every failed run starts, next to successful starts
    assert not np.any(credit.blamed[first_samples])
    assert np.all(credit.slack[first_samples] > 0.1)


def test_credit_is_reported_per_failed_run(paper_fit, paper_data):
    credit = paper_fit.credit
    assert credit.h.shape == credit.slack.shape == credit.sample.shape
    assert credit.points.shape == (sum(len(d) for d in paper_data.failures), 2)
    for demo in paper_data.failures:
        mask = credit.of(demo.id)
        assert mask.sum() == len(demo)
        assert credit.blamed[mask][-1]  # the contact


def test_solver_is_clarabel_and_status_optimal(paper_fit, monkeypatch):
    assert paper_fit.status == "optimal" and paper_fit.model.info["fit"]["solver"] == "clarabel"
    assert paper_fit.build_time > 0 and paper_fit.solve_time > 0
    assert paper_fit.model.info["fit"]["config"]["C"] == 1.0
    assert paper_fit.residuals["max_violation"] <= 1e-6
    assert paper_fit.program.config is paper_fit.config
    called = []
    real = casl.learner.solver.clarabel.DefaultSolver

    def spy(*args):
        called.append(args)
        return real(*args)

    monkeypatch.setattr(casl.learner.solver.clarabel, "DefaultSolver", spy)
    casl.learner.solver.forget_solvers()  # else the fixture's kept solver would solve it
    casl.learner.solve(paper_fit.program)
    assert len(called) == 1 and called[0][-1].direct_solve_method == "qdldl"


def test_a_solver_panic_becomes_a_fit_error(paper_fit, monkeypatch):
    class PanicException(BaseException):  # what pyo3 raises for a Rust panic
        pass

    def panic(*args):
        raise PanicException("index out of bounds")

    monkeypatch.setattr(casl.learner.solver.clarabel, "DefaultSolver", panic)
    casl.learner.solver.forget_solvers()
    with pytest.raises(FitError, match="failed inside: PanicException") as info:
        casl.learner.solve(paper_fit.program)
    assert info.value.status == "solver_error"


def test_fits_keep_no_solver_unless_asked(paper_data):
    casl.learner.solver.forget_solvers()
    casl.fit(paper_data, casl.FitConfig())
    assert casl.learner.solver._KEPT == []  # a fit depends on its input alone, bit for bit
    chosen = casl.fit_config_for(paper_data, service=True)
    assert chosen.config.solver_reuse == 2 and chosen.sources["solver_reuse"] == "service default"


def _rerated(dataset: casl.Dataset, factor: float) -> casl.Dataset:
    """``dataset`` with its first safe run's reward scaled: a re-rating, same rows and centres."""
    demos = list(dataset.demonstrations)
    i = next(k for k, d in enumerate(demos) if d.label == "safe")
    demos[i] = demos[i].model_copy(update={"reward": demos[i].reward * factor})
    return dataset.with_demonstrations(demos)


def _floor_h(result: casl.FitResult, data: casl.Dataset) -> np.ndarray:
    """``h`` on a 2 cm grid over the runs' floor."""
    from casl.drawing import render

    m = result.model
    p = np.concatenate([d.states[:, :2] for d in data.demonstrations])
    lo, hi = p.min(axis=0) - 0.5, p.max(axis=0) + 0.5
    xs, ys = render.floor_grid((lo[0], hi[0], lo[1], hi[1]), 0.02)
    return render.rbf_grid(m.centers, m.theta, m.kernel_widths, m.bias, xs, ys)


def _scripted(world: str, styles: tuple[str, ...]) -> casl.Dataset:
    from casl.simulation.drivers import scripted_dataset

    return scripted_dataset(casl.World.load(world), n_runs=12, seed=0, styles=styles)


@pytest.mark.parametrize("case", ["paper", "doorway", "failure-heavy"])
def test_a_rerating_is_solved_by_the_kept_solver_to_the_same_model(case, paper_data):
    data = {
        "paper": lambda: paper_data,
        "doorway": lambda: _scripted("doorway", ("careful", "average", "daring", "crashing")),
        "failure-heavy": lambda: _scripted("cluttered", ("crashing", "daring")),
    }[case]()
    assert len(data.failures) >= (6 if case == "failure-heavy" else 1)
    casl.learner.solver.forget_solvers()
    cfg = casl.fit_config_for(data, service=True).config
    assert cfg.solver_reuse == 2  # the app's (SERVICE_DEFAULTS)
    first = casl.fit(data, cfg)
    assert not first.solution.reused
    again = casl.fit(_rerated(data, 0.8), cfg)
    assert again.solution.reused  # same sparsity pattern: the solver's setup was skipped
    fresh = casl.fit(_rerated(data, 0.8), cfg.model_copy(update={"solver_reuse": 0}))
    assert not fresh.solution.reused
    assert again.solution.objective == pytest.approx(fresh.solution.objective, rel=1e-9)
    assert np.abs(_floor_h(again, data) - _floor_h(fresh, data)).max() <= 1e-6
    np.testing.assert_array_equal(again.credit.blamed, fresh.credit.blamed)
    assert again.credit.contacts_blamed.all() and fresh.credit.contacts_blamed.all()


def test_a_program_of_another_pattern_gets_a_new_solver(paper_data):
    casl.learner.solver.forget_solvers()
    cfg = casl.FitConfig(solver_reuse=2)  # the app's (SERVICE_DEFAULTS)
    casl.fit(paper_data, cfg)
    fewer = paper_data.with_demonstrations(paper_data.demonstrations[:-1])
    other = casl.fit(fewer, cfg)
    assert not other.solution.reused
    fresh = casl.fit(fewer, cfg.model_copy(update={"solver_reuse": 0}))
    assert other.solution.objective == pytest.approx(fresh.solution.objective, rel=1e-12)


def test_kept_solvers_are_at_most_solver_reuse(paper_data):
    casl.learner.solver.forget_solvers()
    cfg = casl.FitConfig(solver_reuse=1)
    casl.fit(paper_data, cfg)
    casl.fit(paper_data.with_demonstrations(paper_data.demonstrations[:-1]), cfg)
    assert not casl.fit(paper_data, cfg).solution.reused  # the first one's solver was let go
    assert len(casl.learner.solver._KEPT) == 1


def test_a_kept_solver_that_fails_hands_over_to_a_new_one(paper_data, monkeypatch):
    casl.learner.solver.forget_solvers()
    cfg = casl.FitConfig(solver_reuse=2)  # the app's (SERVICE_DEFAULTS)
    casl.fit(paper_data, cfg)
    kept = casl.learner.solver._KEPT[0].solver

    class Broken:
        def update(self, **values):
            raise RuntimeError("stale")

    casl.learner.solver._KEPT[0].solver = Broken()
    result = casl.fit(_rerated(paper_data, 0.9), cfg)
    assert not result.solution.reused and result.status == "optimal"
    assert kept is not casl.learner.solver._KEPT[-1].solver


def test_defaults_are_the_papers():
    cfg = casl.FitConfig()
    assert (cfg.C, cfg.gamma_dyn, cfg.alpha) == (1.0, 0.1, 1.0)


def test_semisafe_runs_meet_the_barrier_condition(paper_fit, paper_data):
    model = paper_fit.model
    dyn = paper_data.dynamics_model()
    assert any(d.label == "semisafe" for d in paper_data.demonstrations)
    for demo in paper_data.demonstrations:
        if demo.label != "semisafe":
            continue
        p = dyn.barrier_point(demo.states)
        lie = np.sum(model.grad(p) * dyn.barrier_velocity(demo.states, demo.controls), axis=1)
        q = lie + paper_fit.config.alpha * model.h(p)
        assert np.mean(q >= paper_fit.config.gamma_dyn - 0.05) >= 0.95  # rows are merged per cell


def _resampled(dataset: casl.Dataset, factor: int) -> casl.Dataset:
    """The same runs sampled ``factor`` times more densely (linear interpolation)."""
    demos = []
    for d in dataset.demonstrations:
        t = np.arange(len(d))
        fine = np.linspace(0, len(d) - 1, (len(d) - 1) * factor + 1)
        states = np.column_stack([np.interp(fine, t, d.states[:, i]) for i in range(2)])
        controls = np.repeat(d.controls, factor, axis=0)[: len(fine)]
        demos.append(
            d.model_copy(update={"states": states, "controls": controls, "dt": dataset.dt / factor})
        )
    return dataset.with_demonstrations(demos)


def test_fit_does_not_depend_on_the_sampling_rate(paper_data, paper_fit):
    dense = _resampled(paper_data, 5)
    result = casl.fit(dense)
    grid = np.stack(np.meshgrid(np.linspace(0, 1, 80), np.linspace(0, 1, 80)), -1).reshape(-1, 2)
    agree = np.mean((result.model.h(grid) < 0) == (paper_fit.model.h(grid) < 0))
    assert agree >= 0.97
    # Once samples are denser than the merge cells, more samples add no rows.
    denser = build_program(_resampled(paper_data, 10))
    assert denser.n_samples > 1.9 * result.n_samples
    assert denser.n_constraints <= 1.1 * result.n_constraints


def test_unexplored_space_is_a_stated_choice(paper_data):
    far = np.array([[5.0, 5.0]])
    optimistic = casl.fit(
        paper_data, casl.FitConfig(unexplored="optimistic", unexplored_margin=0.2)
    )
    pessimistic = casl.fit(
        paper_data, casl.FitConfig(unexplored="pessimistic", unexplored_margin=0.2)
    )
    assert optimistic.model.h(far)[0] == pytest.approx(0.2)
    assert pessimistic.model.h(far)[0] == pytest.approx(-0.2)
    fitted = casl.fit(paper_data, casl.FitConfig(unexplored="fitted"))
    assert fitted.status == "optimal"


def test_only_failures_blame_their_ends(paper_data):
    only = paper_data.with_demonstrations(paper_data.failures)
    result = casl.fit(only)
    credit = result.credit
    for demo in only.demonstrations:
        blamed = credit.blamed[credit.of(demo.id)]
        assert np.all(
            blamed[len(demo) // 2 :]
        )  # nothing vouches for them; the ends carry the weight
    assert result.model.h(np.array([[5.0, 5.0]]))[0] > 0  # optimistic far away, as configured


def test_only_successes_give_a_safe_visited_region(paper_data):
    only = paper_data.with_demonstrations(paper_data.successes)
    result = casl.fit(only)
    assert result.credit.h.size == 0
    points = np.concatenate([d.states for d in only.demonstrations])
    assert np.all(result.model.h(points) >= 0)


def test_one_run_fits(paper_data):
    result = casl.fit(paper_data.with_demonstrations(paper_data.failures[:1]))
    assert result.credit.blamed[-1]


def test_repeated_samples_need_an_explicit_sigma():
    demo = casl.Demonstration(
        id="still",
        label="failure",
        reward=-0.5,
        states=[[0.5, 0.5]] * 20,
        controls=[[0.0, 0.0]] * 20,
    )
    ds = casl.Dataset(dt=0.1, demonstrations=[demo])
    with pytest.raises(InvalidDemonstration, match="pass sigma explicitly"):
        casl.fit(ds)
    result = casl.fit(ds, casl.FitConfig(sigma=0.1))
    assert result.model.h(np.array([[0.5, 0.5]]))[0] <= -0.5 + 1e-6


def _straight_failure(**metadata):
    t = np.linspace(0, 4, 41)
    states = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])  # straight along x at 1 m/s
    controls = np.column_stack([np.ones_like(t), np.zeros_like(t)])
    run = casl.Demonstration(
        id="u", label="failure", reward=-0.5, states=states, controls=controls, metadata=metadata
    )
    return casl.Dataset(dynamics="unicycle", dt=0.1, demonstrations=[run])


def test_unicycle_runs_are_learned_on_the_footprint_rim_and_blame_its_leading_half():
    result = casl.fit(_straight_failure(), casl.FitConfig(sigma=0.3))
    assert result.model.input == "footprint"
    rim = result.credit.points - np.column_stack([np.linspace(0, 4, 41), np.zeros(41)])
    np.testing.assert_allclose(np.hypot(*rim.T), 0.35)  # on the rim of the 0.35 m footprint
    assert np.all(rim[:, 0] >= -1e-9)  # its leading half, driving along +x
    np.testing.assert_allclose(result.credit.contact_points, [[4.35, 0.0]])  # the front, at the end
    assert result.credit.contacts_blamed.all()


def test_a_recorded_contact_is_where_the_run_touched_something():
    result = casl.fit(_straight_failure(contact=[4.25, 0.25]), casl.FitConfig(sigma=0.3))
    np.testing.assert_allclose(result.credit.contact_points, [[4.25, 0.25]])
    assert result.model.h(result.credit.contact_points)[0] <= -0.5 + 1e-6


def test_the_lookahead_barrier_is_still_there_for_v1_style_fits():
    result = casl.fit(_straight_failure(), casl.FitConfig(sigma=0.3, barrier="lookahead"))
    assert result.model.input == "lookahead"
    np.testing.assert_allclose(result.credit.points[-1], [4.3, 0.0])


@pytest.mark.parametrize("world", ["paper", "doorway", "cluttered"])
@pytest.mark.parametrize("seed", [0, 1])
def test_every_contact_of_scripted_runs_is_blamed(world, seed):
    dataset = casl.scripted_dataset(casl.World.load(world), n_runs=8, seed=seed)
    result = casl.fit(dataset)
    assert len(result.credit.contact_h) == len(dataset.failures) > 0
    assert result.credit.contacts_blamed.all(), result.credit.contact_h


def test_every_contact_of_the_paper_scenarios_is_blamed():
    for seed in range(4):
        assert casl.fit(
            casl.paper_dataset(seed=seed), casl.FitConfig()
        ).credit.contacts_blamed.all()


def test_a_contact_beside_a_safe_pass_is_blamed_with_narrow_centres_there():
    """A glancing contact 4 cm from where a successful run passed: one width cannot tell them
    apart, so the fit refines around the contact, and only there."""
    t = np.linspace(0, 3, 31)
    safe = casl.Demonstration(
        id="s",
        label="safe",
        reward=1.0,
        states=np.column_stack([t, np.zeros_like(t), np.zeros_like(t)]),
        controls=np.column_stack([np.ones_like(t), np.zeros_like(t)]),
    )
    y = np.full_like(t, 0.74)  # the rims pass 4 cm apart at y = 0.39 / 0.35
    crash = casl.Demonstration(
        id="f",
        label="failure",
        reward=-0.5,
        states=np.column_stack([t, y, np.zeros_like(t)]),
        controls=np.column_stack([np.ones_like(t), np.zeros_like(t)]),
        metadata={"contact": [1.5, 0.39]},
    )
    ds = casl.Dataset(dynamics="unicycle", dt=0.1, demonstrations=[safe, crash])
    cfg = casl.FitConfig(sigma=0.3)
    plain = casl.learner.fitting.result_of(p := build_program(ds, cfg), casl.learner.solve(p), ds)
    result = casl.fit(ds, cfg)
    assert result.credit.contacts_blamed.all()
    narrow = result.model.kernel_widths < cfg.sigma
    assert narrow.any() == (not plain.credit.contacts_blamed.all())
    if narrow.any():
        assert np.max(
            np.hypot(*(result.model.centers[narrow] - [1.5, 0.39]).T)
        ) <= 0.3 * cfg.sigma * (cfg.fine_reach + 2)


def test_a_contact_the_first_program_keeps_safe_is_fitted_again_and_blamed():
    """Directly: a glancing contact 2 cm from a successful pass, which one width at 0.3 m puts
    at ``h > 0`` (checked first: the plain program misses it), comes out blamed from
    :func:`casl.fit` with narrow centres, and the pass beside it stays safe."""
    t = np.linspace(0, 3, 31)
    runs = [
        casl.Demonstration(
            id=name,
            label=label,
            reward=reward,
            states=np.column_stack([t, np.full_like(t, y), np.zeros_like(t)]),
            controls=np.column_stack([np.ones_like(t), np.zeros_like(t)]),
            metadata=metadata,
        )
        for name, label, reward, y, metadata in (
            ("s", "safe", 1.0, 0.0, {}),
            ("f", "failure", -0.5, 0.72, {"contact": [1.5, 0.37]}),
        )
    ]
    ds = casl.Dataset(dynamics="unicycle", dt=0.1, demonstrations=runs)
    cfg = casl.FitConfig(sigma=0.3)
    plain = casl.learner.fitting.result_of(p := build_program(ds, cfg), casl.learner.solve(p), ds)
    assert not plain.credit.contacts_blamed.any()  # the case refinement is for
    result = casl.fit(ds, cfg)
    assert result.credit.contacts_blamed.all()
    assert result.model.h([[1.5, 0.37]])[0] < 0
    assert np.any(result.model.kernel_widths < cfg.sigma)
    assert np.all(result.model.h(runs[0].states[:, :2]) >= 0)


def test_a_model_that_calls_a_contact_safe_is_reported_so(paper_fit, paper_data):
    """The blame is read off the model, not assumed: shifted up until every contact is safe, the
    fitted model blames none (nor any failure sample), and the summary says so."""
    fitted = paper_fit.model
    credit = casl.credit_of(fitted, paper_data)
    assert credit.contacts_blamed.all() and credit.contact_h.size > 0
    lifted = casl.SafetyModel.from_json_dict(
        {
            **fitted.to_json_dict(),
            "bias": fitted.bias + 1.0 - min(credit.h.min(), credit.contact_h.min()),
        }
    )
    safe = casl.credit_of(lifted, paper_data)
    assert not safe.contacts_blamed.any() and not safe.blamed.any()
    assert safe.summary()["contacts_blamed"] == 0 and safe.summary()["blamed"] == 0


def test_empty_dataset_is_a_clear_error():
    with pytest.raises(InvalidDemonstration, match="no demonstrations"):
        casl.fit(casl.Dataset(dt=0.1))


def test_oversized_program_is_refused_before_solving(paper_data):
    with pytest.raises(FitError, match="max_centers") as info:
        build_program(paper_data, casl.FitConfig(sigma=0.005, max_centers=1000))
    assert info.value.status == "too_large"


def test_config_rejects_out_of_range_values():
    with pytest.raises(ValueError):
        casl.FitConfig(C=0)
    with pytest.raises(ValueError):
        casl.FitConfig(alpha=-1)
    with pytest.raises(ValueError):
        casl.FitConfig(colour="red")
    with pytest.raises(ValueError, match="finite"):
        casl.FitConfig(C=float("inf"))
    with pytest.raises(ValueError, match="center_spacing"):
        casl.FitConfig(center_spacing=0.1)


@pytest.mark.parametrize("spacing", [0.5, 0.75, 0.85])
def test_a_dense_lattice_still_solves(paper_data, spacing):
    """Dropping negligible Gram entries once made a lattice denser than one width indefinite."""
    assert casl.fit(paper_data, casl.FitConfig(center_spacing=spacing)).status in (
        "optimal",
        "optimal_inaccurate",
    )
    scripted = casl.scripted_dataset(casl.World.load("paper"), n_runs=8, seed=0)
    assert casl.fit(
        scripted, casl.fit_config_for(scripted, overrides={"center_spacing": spacing}).config
    ).status in ("optimal", "optimal_inaccurate")


def test_one_rule_chooses_the_settings(paper_data):
    scripted = casl.scripted_dataset(casl.World.load("paper"), n_runs=4, seed=0)
    chosen = casl.fit_config_for(scripted)  # the dataset names the bundled world "paper"
    assert (chosen.config.sigma, chosen.config.unexplored) == (0.3, "pessimistic")
    assert (
        chosen.sources["sigma"] == "world paper" and chosen.sources["merge"] == "unicycle default"
    )
    unknown = scripted.model_copy(update={"world": "my-kitchen"})
    with pytest.raises(casl.InvalidConfig, match=r"world 'my-kitchen'.*no world called"):
        casl.fit_config_for(unknown)  # refused as `--world my-kitchen` is, not ignored
    with pytest.raises(casl.WorldMismatch, match="driven in world 'paper', not 'doorway'"):
        casl.fit_config_for(scripted, "doorway")
    assert casl.fit_config_for(scripted, overrides={"sigma": 0.4}).config.sigma == 0.4
    assert casl.fit_config_for(paper_data).config == casl.FitConfig()
    with pytest.raises(casl.InvalidConfig, match="--sigma"):
        casl.fit_config_for(scripted, overrides={"sigma": -1})
    with pytest.raises(casl.InvalidConfig, match="nosuchworld"):
        casl.fit_config_for(scripted, "nosuchworld")
    assert casl.fit(scripted).config == chosen.config


@pytest.mark.parametrize("unexplored", ["optimistic", "fitted"])
def test_clarabel_matrices_agree_with_the_program_written_in_cvxpy(paper_data, unexplored):
    """An independent cvxpy statement of the paper's program (one row per sample, merge=0) on the
    same centres reaches the same optimum as the sparse matrices handed to Clarabel."""
    import cvxpy as cp

    from casl.core.kernel import rbf_directional, rbf_features, rbf_gram

    data = paper_data.with_demonstrations(paper_data.demonstrations[::2])
    cfg = casl.FitConfig(merge=0.0, unexplored=unexplored)
    program = build_program(data, cfg)
    ours = casl.fit(data, cfg)
    assert np.all(ours.model.kernel_widths == program.sigma)  # no refinement on this data
    dyn = data.dynamics_model()
    c, s = program.centers, program.sigma
    theta = cp.Variable(len(c))
    bias = cp.Variable() if unexplored == "fitted" else cfg.unexplored_margin
    objective = cp.quad_form(theta, cp.psd_wrap(rbf_gram(c, s) + 1e-8 * np.eye(len(c))))
    constraints = []
    for d in data.demonstrations:
        p = dyn.barrier_point(d.states)
        h = rbf_features(p, c, s) @ theta + bias
        if d.is_failure:
            xi = cp.Variable(len(d), nonneg=True)
            share = np.arange(1, len(d) + 1) / len(d)
            weight = (cfg.failure_time_weight + 1) * share**cfg.failure_time_weight
            constraints.append(h <= d.reward + xi)
            objective = objective + cfg.C * (weight @ xi)
            xi_contact = cp.Variable(nonneg=True)  # the contact: the last point, its own slack
            constraints.append(h[len(d) - 1] <= d.reward + xi_contact)
            objective = objective + cfg.C * cfg.contact_penalty * xi_contact
        else:
            constraints.append(h >= d.reward)
        if d.label == "semisafe":
            v = dyn.barrier_velocity(d.states, d.controls)
            lie = rbf_directional(p, v, c, s) @ theta + cfg.alpha * h
            constraints.append(lie >= cfg.gamma_dyn)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == "optimal"
    assert ours.objective == pytest.approx(problem.value, rel=2e-3)


def test_the_cvxpy_form_of_the_program_reaches_the_same_optimum_and_takes_new_constraints(
    paper_data,
):
    cfg = casl.FitConfig()
    ours = casl.fit(paper_data, cfg)
    prog = casl.learner.cvxpy_program(paper_data, cfg)
    same = prog.solve(solver="CLARABEL")
    assert same.objective == pytest.approx(ours.objective, rel=1e-4)
    np.testing.assert_allclose(
        same.model.h(np.array([SCENARIO.obstacle_center])),
        ours.model.h(np.array([SCENARIO.obstacle_center])),
        atol=1e-3,
    )
    corner = np.array([[0.9, 0.1]])  # never driven; ask for it to be unsafe as well
    prog.constraints.append(prog.h(corner) <= -1.0)
    extended = prog.solve(solver="CLARABEL")
    assert (
        extended.model.h(corner)[0] <= -1.0 + 1e-5 and extended.objective >= ours.objective - 1e-6
    )


HALLWAY = Path(__file__).parent / "data" / "worlds" / "hallway.json"


def test_the_frontier_keeps_a_wall_end_beside_close_passes_out_of_the_assists_level():
    # Every successful run of seed 0 passes the end of the hallway's upper wall (4.9, 4.2) about
    # 0.15 m away and nobody touched it: only the frontier says the floor there is unexplored.
    world = casl.World.load(HALLWAY)
    runs = casl.scripted_dataset(world, n_runs=12, seed=0)
    level = casl.FilterConfig().level
    corner = np.array([[4.9, 4.2]])
    without = casl.fit(runs, casl.fit_config_for(runs, world, {"frontier": 0.0}).config)
    assert without.model.h(corner)[0] > level  # what let the assisted chair clip the wall
    default = casl.fit(runs, casl.fit_config_for(runs, world).config)  # the chair's defaults
    assert default.config.frontier == 0.5 and len(default.program.frontier_points) > 0
    assert default.model.h(corner)[0] < level


def test_frontier_width_puts_a_narrow_centre_on_every_frontier_point():
    # No bundled world asks for them now (doorway did: docs/worlds.md); the option stays.
    world = casl.World.load(HALLWAY)
    runs = casl.scripted_dataset(world, n_runs=12, seed=0)
    plain = casl.fit(runs, casl.fit_config_for(runs, world).config)
    narrow = casl.fit(runs, casl.fit_config_for(runs, world, {"frontier_width": 0.4}).config)
    far = narrow.program.frontier_points
    assert len(far) > 0 and len(narrow.model.theta) == len(plain.model.theta) + len(far)
    np.testing.assert_allclose(narrow.model.centers[-len(far) :], far)
    np.testing.assert_allclose(narrow.model.kernel_widths[-len(far) :], 0.4 * plain.model.sigma)


def _line(y: float, run: int, xs: np.ndarray) -> Samples:
    n = len(xs)
    return Samples(
        points=np.column_stack([xs, np.full(n, y)]),
        velocity=np.zeros((n, 2)),
        reward=np.ones(n),
        run=np.full(n, run),
        sample=np.arange(n),
        time_share=(np.arange(n) + 1.0) / n,
    )


def _joined(*parts: Samples) -> Samples:
    return Samples(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in Samples.__dataclass_fields__)
    )


def _frontier_of(samples: Samples) -> np.ndarray:
    cfg = casl.FitConfig(sigma=0.3, unexplored="pessimistic", merge=0.5, frontier=0.5)
    centers = lattice_centers(samples.points, 0.3)
    return frontier(samples, centers, 0.3, cfg)


def _loop(length: float, width: float) -> Samples:
    """Covered floor round a thin strip: runs along both long sides and across both ends."""
    along, across = np.linspace(0.0, length, int(length / 0.05) + 1), np.linspace(0, width, 10)
    return _joined(
        _line(0.0, 0, along),
        _line(width, 1, along),
        *(
            Samples(
                np.column_stack([np.full(10, x), across]),
                np.zeros((10, 2)),
                np.ones(10),
                np.full(10, run),
                np.arange(10),
                np.full(10, 0.5),
            )
            for run, x in ((2, 0.0), (3, length))
        ),
    )


def _between(far: np.ndarray, length: float, width: float) -> np.ndarray:
    x, y = far[:, 0], far[:, 1]
    return (y > 0.05) & (y < width - 0.05) & (x > 0.05) & (x < length - 0.05)


def test_no_frontier_in_a_small_sliver_between_runs_that_passed_on_both_sides():
    # Grid points midway are 0.22 m from every run (beyond the band's start, 0.15 m): without the
    # closing they were frontier points, an obstacle in the middle of driven floor.
    far = _frontier_of(_loop(1.0, 0.45))
    assert not np.any(_between(far, 1.0, 0.45))
    assert np.any(far[:, 1] < -0.1) and np.any(far[:, 1] > 0.6)  # the outer sides keep theirs


def test_a_long_thin_strip_between_runs_keeps_its_frontier_like_a_partition_wall():
    far = _frontier_of(_loop(4.0, 0.45))
    assert np.count_nonzero(_between(far, 4.0, 0.45)) >= 10


def _straight_success(outcome: str | None) -> casl.Dataset:
    t = np.linspace(0, 3, 31)
    states = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])  # along x at 1 m/s
    controls = np.column_stack([np.ones_like(t), np.zeros_like(t)])
    run = casl.Demonstration(
        id="s", label="semisafe", reward=0.6, states=states, controls=controls, outcome=outcome
    )
    return casl.Dataset(dynamics="unicycle", dt=0.1, demonstrations=[run])


def test_a_run_that_reached_the_goal_vouches_for_the_floor_the_assist_reads_ahead_of_its_end():
    """The filter keeps h >= level on the footprint carried ahead; at the last sample of a run
    that reached the goal that disc lies beyond where the chair went, and without these rows the
    assist held the chair short of the goal (doorway: 0.1 m)."""
    cfg = casl.FitConfig(sigma=0.3)
    reached = casl.fit(_straight_success("goal"), cfg)
    stopped = casl.fit(_straight_success("stopped"), cfg)
    points = reached.model.points
    end = np.array([[3.0, 0.0, 0.0]])
    ahead = points.points(reached.model.dynamics_model(), end)[0][~points.learned]
    assert ahead[:, 0].max() == pytest.approx(3.0 + 0.3 + 0.35)
    assert reached.model.h(ahead).min() >= 0.6 - 1e-6  # the run's reward floor
    level = casl.FilterConfig().level
    assert stopped.model.h(ahead).min() < level  # a run the person stopped vouches for no more
    assert casl.SafetyFilter(reached.model).filter(end[0], [0.5, 0.0]).u[0] == pytest.approx(0.5)


def test_no_frontier_ahead_of_where_a_run_ended():
    far = _frontier_of(_line(0.0, 0, np.linspace(0.0, 4.0, 81)))  # ends at (4, 0)
    ahead = np.hypot(far[:, 0] - 4.0, far[:, 1]) < 0.4
    behind = np.hypot(far[:, 0] - 0.0, far[:, 1]) < 0.4  # where it started: no goal there
    assert not np.any(ahead & (far[:, 0] > 4.0)) and np.any(behind & (far[:, 0] < 0.0))


def test_a_contact_made_with_the_assist_on_is_blamed_like_any_other():
    """Issue 26: a run that touched the doorway's wall with the assist correcting (here the
    former rule below the level, whose least-violating input crept into the wall) is a failure
    like any other: the fit puts its contact below zero and blames its last moments exactly as it
    does the same run recorded without the assist."""
    world = casl.World.load("doorway")
    dataset = casl.scripted_dataset(world, n_runs=12, seed=0)
    assist = casl.SafetyFilter(
        casl.fit(dataset).model, config=casl.FilterConfig(below_level="climb")
    )
    sim = casl.Simulator(world, time_limit=20.0)
    sim.reset((3.515, 1.195, -0.964))  # 6 cm from the lower wall's face, facing it
    corrected = 0
    while not sim.done:
        lo, hi = sim.input_bounds()
        result = assist.filter(sim.state, [0.72, 0.0], u_min=lo, u_max=hi)
        corrected += result.active
        sim.step(result.u)
    assert sim.outcome == "collision" and corrected > 10  # touched with the assist correcting
    blamed = {}
    for flag in (True, None):
        run = sim.to_demonstration("touched", **({"assist": True} if flag else {}))
        data = dataset.model_copy(update={"demonstrations": [*dataset.demonstrations, run]})
        fit = casl.fit(data)
        assert fit.model.h([run.metadata["contact"]])[0] < 0.0
        blamed[flag] = fit.credit.blamed[fit.credit.of("touched")]
        assert blamed[flag][-1]
    np.testing.assert_array_equal(blamed[True], blamed[None])


def test_a_residual_program_bounds_what_is_left_of_h_and_takes_no_barrier_condition():
    """``build_program(offset=...)``: every bound less the known part of ``h`` at its point, the
    bias fixed at 0; a barrier condition would need the known part's derivative: refused."""
    world = casl.World.load("paper")
    runs = casl.scripted_dataset(world, n_runs=6, seed=0)
    cfg = casl.fit_config_for(
        runs, overrides={"unexplored": "optimistic", "dynamics_on": "none"}
    ).config
    plain = build_program(runs, cfg)
    shifted = build_program(runs, cfg, offset=lambda p: np.full(len(p), 0.25))
    assert shifted.bias == 0.0
    np.testing.assert_allclose(shifted.lower.reward, plain.lower.reward - 0.25)
    np.testing.assert_allclose(shifted.failure_rows.reward, plain.failure_rows.reward - 0.25)
    np.testing.assert_allclose(shifted.contact_rewards, plain.contact_rewards - 0.25)
    with_dynamics = cfg.model_copy(update={"dynamics_on": "successful"})
    with pytest.raises(casl.InvalidConfig, match="no barrier condition"):
        build_program(runs, with_dynamics, offset=lambda p: np.zeros(len(p)))
