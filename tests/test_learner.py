"""The safety program: what it learns on the paper scenario, and how it treats odd datasets."""

from __future__ import annotations

import numpy as np
import pytest

import casl
from casl.errors import FitError, InvalidDemonstration
from casl.learner import build_program
from casl.metrics import evaluate_fit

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


def test_solver_is_clarabel_and_status_optimal(paper_fit):
    assert paper_fit.status == "optimal"
    assert paper_fit.build_time > 0 and paper_fit.solve_time > 0
    assert paper_fit.model.info["fit"]["config"]["C"] == 1.0


def test_defaults_are_the_papers():
    cfg = casl.FitConfig()
    assert (cfg.C, cfg.gamma_dyn, cfg.alpha) == (1.0, 0.1, 1.0)


def test_semisafe_runs_meet_the_barrier_condition(paper_fit, paper_data):
    model = paper_fit.model
    dyn = paper_data.dynamics_model()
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


def test_unicycle_runs_are_learned_on_the_lookahead_point():
    t = np.linspace(0, 4, 41)
    states = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])  # straight along x at 1 m/s
    controls = np.column_stack([np.ones_like(t), np.zeros_like(t)])
    run = casl.Demonstration(id="u", label="failure", reward=-0.5, states=states, controls=controls)
    ds = casl.Dataset(dynamics="unicycle", dt=0.1, demonstrations=[run])
    result = casl.fit(ds, casl.FitConfig(sigma=0.3))
    assert result.model.input == "lookahead"
    np.testing.assert_allclose(result.credit.points[-1], [4.3, 0.0])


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


@pytest.mark.parametrize("unexplored", ["optimistic", "fitted"])
def test_clarabel_matrices_agree_with_the_program_written_in_cvxpy(paper_data, unexplored):
    """An independent cvxpy statement of the paper's program (one row per sample, merge=0) on the
    same centres reaches the same optimum as the sparse matrices handed to Clarabel."""
    import cvxpy as cp

    from casl.kernel import rbf_directional, rbf_features, rbf_gram

    data = paper_data.with_demonstrations(paper_data.demonstrations[::2])
    cfg = casl.FitConfig(merge=0.0, unexplored=unexplored)
    program = build_program(data, cfg)
    ours = casl.fit(data, cfg)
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
