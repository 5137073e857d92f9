import math

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from casl.dynamics import SingleIntegrator, Unicycle
from casl.errors import InvalidConfig
from casl.filter import SafetyFilter, _solve, _solve2, solve
from casl.model import SafetyModel


def blob_model(dynamics="unicycle", *, depth=3.0, seed=0):
    """h < 0 on a blob around (2, 2), positive around it; random ripples elsewhere."""
    rng = np.random.default_rng(seed)
    centers = np.vstack([[[2.0, 2.0]], rng.uniform(0.0, 4.0, (60, 2))])
    theta = np.concatenate([[-depth], rng.normal(0.0, 0.3, 60)])
    params = {"lookahead": 0.3} if dynamics == "unicycle" else {}
    return SafetyModel(sigma=0.4, centers=centers, theta=theta, bias=0.5, dynamics=dynamics, dynamics_params=params)


MODEL = blob_model()
UNICYCLE = Unicycle()

states = st.tuples(st.floats(0.0, 4.0), st.floats(0.0, 4.0), st.floats(-math.pi, math.pi)).map(np.array)
commands = st.tuples(st.floats(-2.0, 2.0), st.floats(-3.0, 3.0)).map(np.array)
boxes = st.tuples(
    st.floats(-0.5, 1.2), st.floats(-0.5, 1.2), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)
).map(lambda b: (np.array([min(b[0], b[1]), min(b[2], b[3])]), np.array([max(b[0], b[1]), max(b[2], b[3])])))
alphas = st.floats(0.1, 5.0)


def clarabel_qp(problem):
    u = cp.Variable(len(problem.c))
    objective = cp.sum_squares(cp.multiply(np.sqrt(problem.weights), u - problem.u_nominal))
    constraints = [problem.c @ u >= problem.d, u >= problem.u_min, u <= problem.u_max]
    qp = cp.Problem(cp.Minimize(objective), constraints)
    qp.solve(solver=cp.CLARABEL)
    return qp.status, u.value


@settings(max_examples=150, deadline=None)
@given(states, commands, boxes, alphas)
def test_feasible_filtered_input_meets_the_constraint_and_the_bounds(x, u_nominal, box, alpha):
    f = SafetyFilter(MODEL, UNICYCLE, alpha=alpha)
    result = f.filter(x, u_nominal, u_min=box[0], u_max=box[1])
    assert np.all(result.u >= box[0]) and np.all(result.u <= box[1])
    condition = f.barrier_condition(x, result.u)
    if result.feasible:
        assert condition >= -1e-9 and result.violation <= 1e-9
    else:
        assert result.active and result.violation > 0
        assert condition == pytest.approx(-result.violation, abs=1e-9)
        assert not np.array_equal(result.u, u_nominal) or condition < 0


@settings(max_examples=100, deadline=None)
@given(states, commands, alphas)
def test_safe_nominal_comes_back_unchanged(x, u_nominal, alpha):
    f = SafetyFilter(MODEL, UNICYCLE, alpha=alpha)
    in_box = np.all(u_nominal >= UNICYCLE.u_min) and np.all(u_nominal <= UNICYCLE.u_max)
    assume(in_box and f.barrier_condition(x, u_nominal) >= 0)
    result = f.filter(x, u_nominal)
    assert not result.active and result.feasible and result.violation == 0.0
    np.testing.assert_array_equal(result.u, u_nominal)


@settings(max_examples=80, deadline=None)
@given(states, commands, boxes, alphas, st.sampled_from([(1.0, 1.0), (1.0, 0.2), (3.0, 0.5)]))
def test_closed_form_agrees_with_a_clarabel_qp(x, u_nominal, box, alpha, weights):
    f = SafetyFilter(MODEL, UNICYCLE, alpha=alpha, weights=weights)
    problem = f.build(x, u_nominal, u_min=box[0], u_max=box[1])
    result = solve(problem)
    np.testing.assert_array_equal(result.u, f.filter(x, u_nominal, u_min=box[0], u_max=box[1]).u)
    status, u_qp = clarabel_qp(problem)
    slack = problem.c @ result.u - problem.d
    if status == cp.OPTIMAL:
        assert result.feasible or slack > -1e-7  # a box that only just reaches the half-space
        cost = float(problem.weights @ (result.u - problem.u_nominal) ** 2)
        cost_qp = float(problem.weights @ (u_qp - problem.u_nominal) ** 2)
        assert cost <= cost_qp + 1e-6  # as good as the interior-point optimum (and exactly feasible)
        np.testing.assert_allclose(result.u, u_qp, atol=1e-3)
    else:
        assert status == cp.INFEASIBLE
        assert not result.feasible or slack > -1e-7
    if not result.feasible:  # least violation: the largest c . u the box allows
        u = cp.Variable(2)
        lp = cp.Problem(cp.Maximize(problem.c @ u), [u >= problem.u_min, u <= problem.u_max])
        lp.solve(solver=cp.CLARABEL)
        assert problem.c @ result.u == pytest.approx(lp.value, abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.floats(-5, 5),
    boxes,
    commands,
    st.tuples(st.floats(0.01, 10), st.floats(0.01, 10)),
)
def test_the_two_input_solver_agrees_with_the_general_one(c, d, box, u_nominal, weights):
    args = (list(c), d, box[0].tolist(), box[1].tolist(), u_nominal.tolist(), [1 / w for w in weights])
    u2, g2, active2, feasible2 = _solve2(*args)
    u, g, active, feasible = _solve(*args)
    assert (active2, feasible2) == (active, feasible)
    np.testing.assert_allclose(u2, u, rtol=0, atol=1e-12)
    assert g2 == pytest.approx(g, rel=1e-12, abs=1e-12)


def test_unicycle_scalar_path_matches_the_generic_dynamics_contract():
    f = SafetyFilter(MODEL, UNICYCLE, alpha=1.7)
    rng = np.random.default_rng(1)
    for x in rng.uniform([0, 0, -3], [4, 4, 3], (50, 3)):
        p = UNICYCLE.barrier_point(x)
        a, b = UNICYCLE.barrier_rates(x)
        h, grad = MODEL.h_and_grad(p)
        problem = f.build(x, [0.0, 0.0])
        np.testing.assert_allclose(problem.c, grad @ b, rtol=1e-9, atol=1e-9)
        assert problem.d == pytest.approx(-1.7 * h - grad @ a, rel=1e-9, abs=1e-9)
        assert problem.h == pytest.approx(h, rel=1e-9, abs=1e-9)


def test_single_integrator_is_steered_away_from_the_unsafe_blob():
    model = blob_model("single_integrator")
    f = SafetyFilter(model, SingleIntegrator())
    x = np.array([2.0, 1.2])  # below the blob, h small
    assert model.h([x])[0] < 0.5
    result = f.filter(x, [0.0, 1.0])  # straight at it
    assert result.active and result.feasible
    assert result.u[1] < 1.0
    assert f.barrier_condition(x, result.u) >= -1e-9


def test_unicycle_heading_for_the_blob_is_slowed_or_turned():
    f = SafetyFilter(MODEL, UNICYCLE)
    x = np.array([0.9, 2.0, 0.0])
    result = f.filter(x, [1.2, 0.0])
    assert result.active and result.feasible
    assert result.u[0] < 1.2 or abs(result.u[1]) > 0


def test_infeasible_step_returns_the_least_violating_input_and_says_so():
    model = blob_model(depth=30.0)
    f = SafetyFilter(model, UNICYCLE)
    x = np.array([1.7, 2.0, 0.0])  # look-ahead point at the bottom of {h < 0}
    nominal = np.array([1.0, 0.0])
    result = f.filter(x, nominal, u_min=[0.9, -0.1], u_max=[1.1, 0.1])
    assert not result.feasible and result.violation > 0 and result.h < 0
    assert not np.array_equal(result.u, nominal)
    problem = f.build(x, nominal, u_min=[0.9, -0.1], u_max=[1.1, 0.1])
    corner = np.where(problem.c > 0, problem.u_max, problem.u_min)
    np.testing.assert_array_equal(result.u, corner)


def test_a_filter_that_cannot_tell_which_way_is_safe_stops():
    flat = SafetyModel(sigma=1.0, centers=[[0.0, 0.0]], theta=[0.0], bias=-1.0, dynamics="unicycle", dynamics_params={"lookahead": 0.3})
    result = SafetyFilter(flat, UNICYCLE).filter([1.0, 1.0, 0.0], [1.2, 0.5])
    assert not result.feasible and result.violation == pytest.approx(1.0)
    np.testing.assert_array_equal(result.u, [0.0, 0.0])


def test_nominal_outside_the_box_is_clipped_without_counting_as_an_intervention():
    f = SafetyFilter(MODEL, UNICYCLE)
    x = np.array([0.2, 0.2, math.pi])  # facing away from the blob
    result = f.filter(x, [-3.0, 0.0])
    if f.barrier_condition(x, [-0.5, 0.0]) >= 0:
        assert not result.active
        np.testing.assert_array_equal(result.u, [-0.5, 0.0])


def test_a_positive_level_keeps_the_chair_further_inside_the_safe_set():
    x = np.array([0.9, 2.0, 0.0])
    plain = SafetyFilter(MODEL, UNICYCLE).filter(x, [1.2, 0.0])
    strict = SafetyFilter(MODEL, UNICYCLE, level=0.5)
    result = strict.filter(x, [1.2, 0.0])
    assert strict.barrier_condition(x, result.u) >= -1e-9
    problem = strict.build(x, [1.2, 0.0])
    assert problem.d == pytest.approx(1.0 * (0.5 - problem.h))
    assert np.hypot(*(result.u - [1.2, 0.0])) >= np.hypot(*(plain.u - [1.2, 0.0]))


def test_filter_refuses_mismatched_models_and_empty_boxes():
    with pytest.raises(InvalidConfig, match="single_integrator"):
        SafetyFilter(blob_model("single_integrator"), UNICYCLE)
    with pytest.raises(InvalidConfig, match="look-ahead"):
        SafetyFilter(MODEL, Unicycle(lookahead=0.5))
    with pytest.raises(InvalidConfig, match="alpha"):
        SafetyFilter(MODEL, UNICYCLE, alpha=0.0)
    with pytest.raises(InvalidConfig, match="empty input box"):
        SafetyFilter(MODEL, UNICYCLE).filter([1, 1, 0], [0, 0], u_min=[1.3, 0.0])
