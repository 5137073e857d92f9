import dataclasses
import math

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from casl.core.barrier import BarrierPoints
from casl.core.dynamics import SingleIntegrator, Unicycle
from casl.core.errors import InvalidConfig
from casl.core.model import SafetyModel
from casl.filter import (
    FilterConfig,
    FilterProblem,
    SafetyFilter,
    _best_candidate,
    _solve,
    _solve2,
    solve,
)
from casl.filter.config import HOLD_SLACK
from casl.filter.sectors import CARRIED


def blob_model(dynamics="unicycle", *, depth=3.0, seed=0):
    """h < 0 on a blob around (2, 2), positive around it; random ripples elsewhere."""
    rng = np.random.default_rng(seed)
    centers = np.vstack([[[2.0, 2.0]], rng.uniform(0.0, 4.0, (60, 2))])
    theta = np.concatenate([[-depth], rng.normal(0.0, 0.3, 60)])
    params = {"lookahead": 0.3} if dynamics == "unicycle" else {}
    return SafetyModel(
        sigma=0.4, centers=centers, theta=theta, bias=0.5, dynamics=dynamics, dynamics_params=params
    )


MODEL = blob_model()  # h on the one look-ahead point (casl.model/v1)
UNICYCLE = Unicycle()
CLIMB = FilterConfig(below_level="climb")  # the former rule below the level, kept as an option


def footprint_blob(*, depth=3.0, seed=0):
    """The blob model read on the footprint's rim and the rim carried ahead (casl.model/v2)."""
    m = blob_model(depth=depth, seed=seed)
    return SafetyModel(
        sigma=m.sigma,
        centers=m.centers,
        theta=m.theta,
        bias=m.bias,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )


FOOTPRINT = footprint_blob()

states = st.tuples(st.floats(0.0, 4.0), st.floats(0.0, 4.0), st.floats(-math.pi, math.pi)).map(
    np.array
)
commands = st.tuples(st.floats(-2.0, 2.0), st.floats(-3.0, 3.0)).map(np.array)
boxes = st.tuples(
    st.floats(-0.5, 1.2), st.floats(-0.5, 1.2), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)
).map(
    lambda b: (
        np.array([min(b[0], b[1]), min(b[2], b[3])]),
        np.array([max(b[0], b[1]), max(b[2], b[3])]),
    )
)
alphas = st.floats(0.1, 5.0)


def clarabel_qp(problem):
    u = cp.Variable(problem.c.shape[1])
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
    else:  # never the nominal passed through: flagged, with the violation it leaves
        assert result.active and result.violation > 0
        assert condition == pytest.approx(-result.violation, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(states, commands, alphas)
def test_safe_nominal_comes_back_unchanged(x, u_nominal, alpha):
    f = SafetyFilter(MODEL, UNICYCLE, alpha=alpha)
    in_box = np.all(u_nominal >= f.u_min) and np.all(u_nominal <= f.u_max)  # the assist's box
    assume(in_box and f.barrier_condition(x, u_nominal) >= 0)
    result = f.filter(x, u_nominal)
    assert not result.active and result.feasible and result.violation == 0.0
    np.testing.assert_array_equal(result.u, u_nominal)


@settings(max_examples=80, deadline=None)
@given(states, commands, boxes, alphas, st.sampled_from([(1.0, 1.0), (1.0, 0.2), (3.0, 0.5)]))
def test_closed_form_agrees_with_a_clarabel_qp(x, u_nominal, box, alpha, weights):
    f = SafetyFilter(MODEL, UNICYCLE, config=CLIMB, alpha=alpha, weights=weights)
    problem = f.build(x, u_nominal, u_min=box[0], u_max=box[1])
    result = solve(problem)
    np.testing.assert_array_equal(result.u, f.filter(x, u_nominal, u_min=box[0], u_max=box[1]).u)
    status, u_qp = clarabel_qp(problem)
    assume(status in (cp.OPTIMAL, cp.INFEASIBLE))  # the reference must decide (not user_limit)
    slack = float(np.min(problem.c @ result.u - problem.d))
    if status == cp.OPTIMAL:
        assert result.feasible or slack > -1e-7  # a box that only just reaches the half-space
        cost = float(problem.weights @ (result.u - problem.u_nominal) ** 2)
        cost_qp = float(problem.weights @ (u_qp - problem.u_nominal) ** 2)
        assert (
            cost <= cost_qp + 1e-6
        )  # as good as the interior-point optimum (and exactly feasible)
        np.testing.assert_allclose(result.u, u_qp, atol=1e-3)
    else:
        assert status == cp.INFEASIBLE
        assert not result.feasible or slack > -1e-7
    if not result.feasible:  # least violation: the largest c . u the box allows
        u = cp.Variable(2)
        lp = cp.Problem(cp.Maximize(problem.c[0] @ u), [u >= problem.u_min, u <= problem.u_max])
        lp.solve(solver=cp.CLARABEL)
        assert problem.c[0] @ result.u == pytest.approx(lp.value, abs=1e-6)


@settings(max_examples=120, deadline=None)
@given(states, commands, boxes, alphas, st.sampled_from([(1.0, 1.0), (1.0, 0.02), (3.0, 0.5)]))
def test_several_rows_agree_with_a_clarabel_qp(x, u_nominal, box, alpha, weights):
    """The footprint's rows (one per barrier point in use) against the same QP in Clarabel."""
    f = SafetyFilter(FOOTPRINT, UNICYCLE, config=CLIMB, alpha=alpha, weights=weights, level=0.3)
    problem = f.build(x, u_nominal, u_min=box[0], u_max=box[1])
    result = solve(problem)
    np.testing.assert_array_equal(result.u, f.filter(x, u_nominal, u_min=box[0], u_max=box[1]).u)
    assert np.all(result.u >= problem.u_min - 1e-12) and np.all(result.u <= problem.u_max + 1e-12)
    status, u_qp = clarabel_qp(problem)
    assume(status in (cp.OPTIMAL, cp.INFEASIBLE))  # the reference must decide (not user_limit)
    worst = float(np.min(problem.c @ result.u - problem.d))
    if status == cp.OPTIMAL:
        assert result.feasible or worst > -1e-7
        cost = float(problem.weights @ (result.u - problem.u_nominal) ** 2)
        cost_qp = float(problem.weights @ (u_qp - problem.u_nominal) ** 2)
        assert cost <= cost_qp + 1e-6 and worst >= -1e-7
    else:
        assert status == cp.INFEASIBLE
        assert not result.feasible and result.violation == pytest.approx(-worst, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    st.floats(-5, 5),
    boxes,
    commands,
    st.tuples(st.floats(0.01, 10), st.floats(0.01, 10)),
)
def test_the_two_input_solver_agrees_with_the_general_one(c, d, box, u_nominal, weights):
    args = (
        list(c),
        d,
        box[0].tolist(),
        box[1].tolist(),
        u_nominal.tolist(),
        [1 / w for w in weights],
    )
    u2, g2, active2, feasible2 = _solve2(*args)
    u, g, active, feasible = _solve(*args)
    assert (active2, feasible2) == (active, feasible)
    np.testing.assert_allclose(u2, u, rtol=0, atol=1e-12)
    assert g2 == pytest.approx(g, rel=1e-12, abs=1e-12)


def phi(f: SafetyFilter, s):
    """The filter's extended class-K function at one barrier point: ``alpha s`` at or above the
    level; below it ``recovery s`` ("climb") or nothing ("hold": the level is taken down to the
    point's own ``h``, less HOLD_SLACK)."""
    s = np.asarray(s)
    if f.below_level == "hold":  # and h may fall at a rounding-sized rate (HOLD_SLACK)
        return f.alpha * np.maximum(s, 0.0) + HOLD_SLACK
    return np.where(s >= 0, f.alpha * s, f.recovery * s)


def test_unicycle_scalar_path_matches_the_generic_dynamics_contract():
    f = SafetyFilter(MODEL, UNICYCLE, alpha=1.7)
    rng = np.random.default_rng(1)
    for x in rng.uniform([0, 0, -3], [4, 4, 3], (50, 3)):
        p = UNICYCLE.barrier_point(x)
        a, b = UNICYCLE.barrier_rates(x)
        h, grad = MODEL.h_and_grad(p)
        problem = f.build(
            x, [0.0, 0.0]
        )  # only the centres near the chair count (1.6e-8 |theta| cut)
        np.testing.assert_allclose(problem.c[0], grad @ b, rtol=1e-7, atol=1e-7)
        assert problem.d[0] == pytest.approx(-phi(f, h - f.level) - grad @ a, rel=1e-7, abs=1e-7)
        assert problem.h == pytest.approx(h, rel=1e-7, abs=1e-7)


@pytest.mark.parametrize("below", ["hold", "climb"])
def test_footprint_rows_are_the_barrier_condition_at_each_point_in_use(below):
    """Finite differences of h at the rim points along the unicycle's motion give the rows (a
    rear point's condition below the level is ``hdot >= 0``: it guards reversing only; holding,
    every point's is, and the rim points ahead of the heading guard driving forward at
    ``front_level`` 0 where their ``h`` is not negative)."""
    f = SafetyFilter(
        FOOTPRINT, UNICYCLE, config=FilterConfig(below_level=below), alpha=1.3, level=0.2
    )
    rear = FOOTPRINT.points.rear_flags
    rims = FOOTPRINT.points.rims
    rng = np.random.default_rng(2)
    eps = 1e-6
    checked = 0

    def rates(x, u):
        pts0 = FOOTPRINT.barrier_points(x[None])[0]
        pts1 = FOOTPRINT.barrier_points(UNICYCLE.step(x, u, eps)[None])[0]
        return (FOOTPRINT.h(pts1) - FOOTPRINT.h(pts0)) / eps, FOOTPRINT.h(pts0)

    for x in rng.uniform([0, 0, -3], [4, 4, 3], (30, 3)):
        forward, h = rates(x, [1.0, 0.0])  # c_k0 of every point
        behind = rims @ (np.cos(x[2]), np.sin(x[2])) < 0
        front = rear & ~behind & (forward < 0) & (h >= 0) if below == "hold" else rear & False
        if np.any(rear & (np.abs(forward) < 1e-3)) or np.any(rear & (np.abs(h) < 1e-3)):
            continue  # a rim row on the edge of being kept: finite differences cannot tell
        kept = ~rear | (behind & (forward > 0)) | front
        c, d, _ = f._constraints(x)
        assert len(d) == int(kept.sum())  # every point in use has its row, no other has one
        gain = np.where(front, 1.3 * h, phi(f, h - 0.2))
        for u in ([0.0, 1.0], [1.0, 0.0], [-0.4, 0.7]):
            moved, _ = rates(x, u)
            conditions = np.sort(
                (moved + np.where(rear & ~front, np.maximum(gain, 0.0), gain))[kept]
            )
            np.testing.assert_allclose(np.sort(c @ u - d), conditions, atol=2e-4)
        checked += 1
    assert checked >= 20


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
    flat_out = np.array([f.u_max[0], 0.0])  # the fastest the box allows, straight at the blob
    assert f.barrier_condition(x, flat_out) < 0  # unfiltered, it breaks the condition
    result = f.filter(x, flat_out)
    assert result.active and result.feasible
    assert result.u[0] < flat_out[0] - 1e-3 or abs(result.u[1]) > 1e-3
    assert f.barrier_condition(x, result.u) >= -1e-9


def test_infeasible_step_returns_the_least_violating_input_and_says_so():
    model = blob_model(depth=30.0)
    f = SafetyFilter(model, UNICYCLE)
    x = np.array([1.7, 2.0, 0.0])  # look-ahead point at the bottom of {h < 0}
    nominal = np.array([1.0, 0.0])
    result = f.filter(x, nominal, u_min=[0.9, -0.1], u_max=[1.1, 0.1])
    assert not result.feasible and result.violation > 0 and result.h < 0
    assert not np.array_equal(result.u, nominal)
    problem = f.build(x, nominal, u_min=[0.9, -0.1], u_max=[1.1, 0.1])
    corner = np.where(problem.c[0] > 0, problem.u_max, problem.u_min)
    np.testing.assert_array_equal(result.u, corner)


def test_a_climbing_filter_that_cannot_tell_which_way_is_safe_stops():
    flat = SafetyModel(
        sigma=1.0,
        centers=[[0.0, 0.0]],
        theta=[0.0],
        bias=-1.0,
        dynamics="unicycle",
        dynamics_params={"lookahead": 0.3},
    )
    f = SafetyFilter(flat, UNICYCLE, config=CLIMB, alpha=1.0, level=0.0)
    result = f.filter([1.0, 1.0, 0.0], [1.2, 0.5])
    # h = -1, below the level 0: the row asks hdot >= recovery (0 - h), which nothing meets
    assert not result.feasible and result.violation == pytest.approx(f.recovery * 1.0)
    np.testing.assert_array_equal(result.u, [0.0, 0.0])
    # holding, it asks only that h falls no further, which no input makes it do here
    holding = SafetyFilter(flat, UNICYCLE, alpha=1.0, level=0.0)
    held = holding.filter([1.0, 1.0, 0.0], [1.2, 0.5])
    assert held.feasible and not held.active and held.u.tolist() == [holding.top_speed, 0.5]


def test_a_rear_point_below_the_level_forbids_reversing_and_pushes_nothing():
    """The footprint's rim guards reversing only (casl.core.barrier). Behind the chair, in h < 0, it
    keeps the chair from backing into that floor but does not drive it forward: asked to make h
    climb there, a rim whose gradient lay across the heading needed more speed than the chair
    has, and the filter held the chair still for good (doorway, docs/worlds.md)."""
    x0 = 2.0
    model = SafetyModel(
        sigma=0.1,
        centers=[[x0 - UNICYCLE.radius - 0.02, 0.0]],  # just behind the rim at the back
        theta=[-3.0],
        bias=2.0,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )
    f = SafetyFilter(model)
    x = np.array([x0, 0.0, 0.0])
    still = f.filter(x, [0.0, 0.0])
    assert still.h < 0.0 and still.feasible and not still.active
    np.testing.assert_array_equal(still.u, [0.0, 0.0])
    back = f.filter(x, [-0.3, 0.0])
    assert back.active and back.u[0] == pytest.approx(0.0, abs=1e-6)  # HOLD_SLACK
    np.testing.assert_array_equal(f.filter(x, [0.5, 0.2]).u, [0.5, 0.2])


def test_nominal_outside_the_box_is_clipped_without_counting_as_an_intervention():
    safe = SafetyModel(sigma=1.0, centers=[[0.0, 0.0]], theta=[0.0], bias=5.0, dynamics="unicycle")
    f = SafetyFilter(safe, UNICYCLE)
    result = f.filter([0.2, 0.2, math.pi], [-3.0, 0.0])
    assert not result.active and result.feasible
    np.testing.assert_array_equal(result.u, [-0.5, 0.0])


def test_a_positive_level_keeps_the_chair_further_inside_the_safe_set():
    x = np.array([0.9, 2.0, 0.0])
    # the QP's step alone: held, a straight command would be turned toward the way out
    no_steer = FilterConfig(steer_when_held=False)
    plain = SafetyFilter(MODEL, UNICYCLE, config=no_steer, alpha=1.0, level=0.0).filter(x, [1.2, 0])
    strict = SafetyFilter(MODEL, UNICYCLE, config=no_steer, alpha=1.0, level=0.5)
    result = strict.filter(x, [1.2, 0.0])
    assert strict.barrier_condition(x, result.u) >= -1e-9
    problem = strict.build(x, [1.2, 0.0])
    assert problem.d[0] == pytest.approx(-phi(strict, problem.h - 0.5))
    assert np.hypot(*(result.u - [1.2, 0.0])) >= np.hypot(*(plain.u - [1.2, 0.0]))


def test_filter_refuses_mismatched_models_and_empty_boxes():
    with pytest.raises(InvalidConfig, match="single_integrator"):
        SafetyFilter(blob_model("single_integrator"), UNICYCLE)
    with pytest.raises(InvalidConfig, match="look-ahead"):
        SafetyFilter(MODEL, Unicycle(lookahead=0.5))
    with pytest.raises(InvalidConfig, match="alpha"):
        SafetyFilter(MODEL, UNICYCLE, alpha=0.0)
    with pytest.raises(InvalidConfig, match="recovery"):
        SafetyFilter(MODEL, UNICYCLE, recovery=-1.0)
    with pytest.raises(InvalidConfig, match="empty input box"):
        SafetyFilter(MODEL, UNICYCLE).filter([1, 1, 0], [0, 0], u_min=[1.3, 0.0])
    with pytest.raises(InvalidConfig, match=r"footprint of radius 0\.35"):
        SafetyFilter(FOOTPRINT, Unicycle(radius=0.45))
    with pytest.raises(InvalidConfig, match="look-ahead"):
        SafetyFilter(FOOTPRINT, Unicycle(lookahead=0.2))


def test_the_default_assist_is_the_filter_config_defaults():
    f = SafetyFilter(FOOTPRINT)
    defaults = FilterConfig()
    assert (f.alpha, f.recovery, f.level) == (defaults.alpha, defaults.recovery, defaults.level)
    assert f.weights.tolist() == [1.0, defaults.turn_weight]
    assert f.dynamics.params() == FOOTPRINT.dynamics_model().params()
    custom = SafetyFilter(FOOTPRINT, config=FilterConfig(alpha=0.5, level=0.1, turn_weight=0.3))
    assert (custom.alpha, custom.level, custom.weights.tolist()) == (0.5, 0.1, [1.0, 0.3])


def wall_model(x_wall: float) -> SafetyModel:
    """h falls to -1 across a wall at x = x_wall (many centres along it), rising to 1 elsewhere."""
    ys = np.arange(-3.0, 3.01, 0.2)
    centres = np.column_stack([np.full(len(ys), x_wall), ys])
    return SafetyModel(
        sigma=0.3,
        centers=centres,
        theta=np.full(len(ys), -1.3),
        bias=1.0,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )


def test_above_the_level_the_recovery_gain_changes_no_row():
    """``recovery`` only sets how fast ``h`` must climb back at a point below the level: where
    every point in use is above it, the rows are those of a linear class-K function."""
    model = wall_model(0.9)
    gentle = SafetyFilter(model, UNICYCLE, config=CLIMB)
    linear = SafetyFilter(model, UNICYCLE, config=CLIMB, recovery=2.0)
    rng = np.random.default_rng(3)
    checked = gentler = 0
    for x in np.column_stack(
        [rng.uniform(-2.0, 0.5, 200), rng.uniform(-1, 1, 200), rng.uniform(-3, 3, 200)]
    ):
        (c1, d1, h1), (c2, d2, _) = gentle._constraints(x), linear._constraints(x)
        np.testing.assert_array_equal(c1, c2)
        if h1 >= gentle.level:
            np.testing.assert_array_equal(d1, d2)
            checked += 1
        else:  # below the level every row asking a climb asks a gentler one (a rear row asks none)
            assert np.all(d1 <= d2) and np.all((d1 < d2) == (d2 > 0.0))
            gentler += bool(np.any(d1 < d2))
    assert 20 < checked < 200 and gentler > 20


def test_facing_a_wall_with_the_ring_ahead_below_the_level_the_chair_backs_off_as_asked():
    """The chair 0.9 m from a wall, facing it: its footprint is safe but the ring carried ahead
    lies below the level. Climbing back at ``alpha`` would need more than the box's reversing
    speed; at ``recovery`` some bounded input meets every row, and the filter backs the chair
    off rather than falling back to its least-violating input."""
    model, x = wall_model(0.9), np.array([0.0, 0.0, 0.0])
    assert SafetyFilter(model, UNICYCLE, config=CLIMB, recovery=2.0).feasible(x) is False
    result = SafetyFilter(model, UNICYCLE, config=CLIMB).filter(x, [1.2, 0.0])
    # feasible: no violation, to rounding (the Python step's slack is a difference of floats)
    assert result.feasible and result.violation == pytest.approx(0.0, abs=1e-12)
    assert -0.5 <= result.u[0] < 0.0


def test_turning_on_the_spot_moves_no_part_of_the_footprint():
    """A round chair turning moves none of its body: the rows of its rim hold no omega; only the
    rim carried ahead turns with the chair (climbing: toward a wall slowed, away from it free;
    holding, never blocked: test_turning_in_place_is_never_blocked)."""
    f = SafetyFilter(wall_model(0.9), UNICYCLE, config=CLIMB, level=0.3)  # a wall to the right
    x = np.array([0.0, 0.0, np.pi / 2])  # facing +y
    _, b = FOOTPRINT.points.rates(UNICYCLE, x)
    learned = FOOTPRINT.points.learned
    assert np.all(b[learned, :, 1] == 0.0) and np.all(np.abs(b[~learned, :, 1]).sum(axis=1) > 0)
    away = f.filter(x, [0.0, 1.5])
    assert not away.active and away.u == pytest.approx([0.0, 1.5])
    toward = f.filter(x, [0.0, -1.5])
    assert toward.active and toward.feasible and toward.u[1] > -1.5


@pytest.mark.parametrize("backend", ["auto", "python"])
def test_reversing_into_a_wall_is_braked_and_driving_away_is_not(backend):
    """Each step, compiled where there is one and in Python: the rear rows guard reversing."""
    f = SafetyFilter(wall_model(-0.75), UNICYCLE, level=0.3, backend=backend)  # the wall behind
    x = np.array([0.0, 0.0, 0.0])
    back = f.filter(x, [-0.5, 0.0])
    assert back.active and back.u[0] > -0.5
    ahead = f.filter(x, [0.9, 0.0])  # below the top speed
    assert not ahead.active and ahead.u == pytest.approx([0.9, 0.0])


@pytest.mark.parametrize("backend", ["auto", "python"])
def test_a_rear_point_alone_brakes_reversing_toward_a_wall_behind(backend):
    """A metre from the wall only the rear rim is near it: the carried-ahead points see h above
    the level and allow reversing at 0.5 m/s, the rear row alone brakes it (to about 0.14)."""
    f = SafetyFilter(wall_model(-0.75), UNICYCLE, level=0.3, backend=backend)
    x = np.array([0.25, 0.0, 0.0])
    table, rear = f._footprint_table(x)
    front = [row for row, is_rear in zip(table, rear, strict=True) if not is_rear]
    assert all(c0 * -0.5 >= f.alpha * (f.level - h - f.model.bias) for c0, _, h in front)
    back = f.filter(x, [-0.5, 0.0])
    assert back.active and -0.2 < back.u[0] < -0.1


def test_the_assist_drives_no_faster_than_the_chair_can_stop_within_its_lookahead():
    f = SafetyFilter(wall_model(-5.0))  # the wall far behind: nothing to brake for
    top = math.sqrt(2 * 1.5 * 0.3)  # the chair's 1.5 m/s^2 and its 0.3 m look-ahead
    assert f.top_speed == pytest.approx(top) and f.u_max[0] == pytest.approx(top)
    assert f.filter([0.0, 0.0, 0.0], [1.2, 0.0]).u == pytest.approx([top, 0.0])
    unlimited = SafetyFilter(wall_model(-5.0), config=FilterConfig(braking=None))
    assert unlimited.top_speed is None and unlimited.u_max[0] == 1.2
    assert SafetyFilter(wall_model(-5.0), config=FilterConfig(braking=6.0)).u_max[0] == 1.2


def test_flat_out_anywhere_the_filtered_speed_stays_at_or_below_the_top_speed():
    """The fit's own model, states anywhere on its floor and any heading, the stick flat out:
    never faster than the chair can stop within its look-ahead, in either backend."""
    rng = np.random.default_rng(3)
    for backend in ("auto", "python"):
        f = SafetyFilter(FOOTPRINT, backend=backend)
        assert f.top_speed is not None and f.top_speed < 1.2
        xs = np.column_stack([rng.uniform(-1.0, 5.0, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
        speeds = [f.filter(x, [1.2, 0.0]).u[0] for x in xs]
        assert max(speeds) <= f.top_speed + 1e-12
        assert max(speeds) == pytest.approx(f.top_speed)  # free floor: at the top speed


def test_a_chair_still_faster_than_the_top_speed_slows_down_as_fast_as_it_can():
    f = SafetyFilter(wall_model(-5.0))
    slowing = f.filter([0.0, 0.0, 0.0], [1.2, 0.0], u_min=[1.17, -1.5], u_max=[1.2, 1.5])
    assert slowing.u == pytest.approx([1.17, 0.0])
    with pytest.raises(InvalidConfig, match="empty input box"):
        f.filter([0.0, 0.0, 0.0], [1.2, 0.0], u_min=[1.3, -1.5], u_max=[1.4, 1.5])


def post_inside_a_turn(points: BarrierPoints) -> SafetyModel:
    """h = 1 less a narrow dip (below 0 within 0.12 m, below 0.4 within 0.16 m) at a post 0.15 m
    right of the centre of the chair's 0.6 m left turn from the origin: inside the path of the
    rim carried ahead, outside the chair's inner side's."""
    return SafetyModel(
        sigma=0.105,
        centers=np.array([[0.15, 0.6]]),
        theta=np.array([-1.93]),
        bias=1.0,
        dynamics="unicycle",
        barrier=points,
    )


def lowest_h_on_the_chair_turning_left(model: SafetyModel, filtered: bool) -> float:
    """The least ``h`` on the chair's whole footprint (256 rim points) over one full left turn
    of the command (0.6 m/s, 1 rad/s) from the origin, the assist on or off."""
    f = SafetyFilter(model, UNICYCLE, level=0.4)
    ring = UNICYCLE.radius * np.column_stack(
        [
            np.cos(np.linspace(0, 2 * np.pi, 256, endpoint=False)),
            np.sin(np.linspace(0, 2 * np.pi, 256, endpoint=False)),
        ]
    )
    x, lowest, dt = np.zeros(3), math.inf, 0.02
    for _ in range(int(2 * math.pi / dt)):
        v, w = f.filter(x, [0.6, 1.0]).u if filtered else (0.6, 1.0)
        x = x + dt * np.array([v * math.cos(x[2]), v * math.sin(x[2]), w])
        lowest = min(lowest, float(model.h(x[:2] + ring).min()))
    return lowest


def test_the_chairs_inner_side_stays_in_the_kept_set_round_a_post_inside_a_turn():
    """In a turn the axle runs inside the look-ahead point's path, so the chair's inner side sweeps
    floor the rim carried ahead never covers; the rim carried halfway covers it."""
    points = BarrierPoints.footprint(UNICYCLE, 8)
    model = post_inside_a_turn(points)
    assert lowest_h_on_the_chair_turning_left(model, filtered=False) < 0.0  # it would touch
    assert lowest_h_on_the_chair_turning_left(model, filtered=True) >= 0.4 - 0.05
    halfway = np.isclose(points.anchors[:, 0], UNICYCLE.lookahead / 2)
    assert halfway.sum() == 8
    without = BarrierPoints(
        "footprint",
        points.anchors[~halfway],
        points.rims[~halfway],
        points.learned[~halfway],
        points.rear_flags[~halfway],
    )
    assert lowest_h_on_the_chair_turning_left(post_inside_a_turn(without), filtered=True) < 0.2


def reference_rows(f: SafetyFilter, x, *, rears=False):
    """The rows straight from the definitions: full kernel sums at every barrier point, ``c_k =
    grad h B_k``, ``d_k = -phi(h_k - level) - grad h . a_k`` (:func:`phi`); a rear point only
    while its rim is behind the heading and the row bounds reversing (``c_k0 > 0``); holding, the
    same rim point while it is ahead of the heading, where ``h >= 0`` and the row bounds driving
    forward (``c_k0 < 0``), with ``phi`` toward ``front_level`` instead. ``rears``: also which rows
    are rear points'."""
    model, dyn = f.model, f.dynamics
    pts = model.barrier_points(x[None])[0]
    a, b = model.points.rates(dyn, x)
    h, grad = model.h(pts), model.grad(pts)
    c = np.einsum("kp,kpm->km", grad, b)
    behind = model.points.rims @ (math.cos(x[2]), math.sin(x[2])) < 0.0
    rear = model.points.rear_flags
    fl = f.config.front_level if f.below_level == "hold" else None
    front = rear & ~behind & (c[:, 0] < 0.0) & (h >= 0.0) if fl is not None else rear & False
    keep = ~rear | (behind & (c[:, 0] > 0.0)) | front
    drift = np.einsum("kp,kp->k", grad, a)
    d = -phi(f, h - f.level) - drift
    if f._creep:  # a margins model: below its level it may fall at the creep speed, toward 0
        creep = np.minimum(f._creep * np.abs(c[:, 0]), f.alpha * h)
        d = np.where(h > 0.0, np.minimum(d + HOLD_SLACK, -creep - drift) - HOLD_SLACK, d)
    if fl is not None:
        d = np.where(front, -f.alpha * np.maximum(h - fl, 0.0) - HOLD_SLACK, d)
    if f.below_level == "climb":
        d = np.where(rear, np.minimum(d, 0.0), d)  # below the level a rear row forbids reversing
    low = float(h[~rear | behind | (fl is not None)].min())
    behind_rows = rear & ~front
    return (c[keep], d[keep], low, behind_rows[keep]) if rears else (c[keep], d[keep], low)


def lattice_footprint_model(seed=0):
    """Centres where the learner puts them (a lattice over the visited floor, casl.core.kernel),
    random weights: the filter's lattice path (casl.core.local_kernel)."""
    from casl.core.kernel import lattice_centers

    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.12, (300, 2)), axis=0) + 2.0
    centres = lattice_centers(walk, 0.3)
    return SafetyModel(
        sigma=0.3,
        centers=centres,
        theta=rng.normal(0.0, 1.5, len(centres)),
        bias=0.3,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )


def margins_lattice_model(seed=0):
    """:func:`lattice_footprint_model` marked as a margins model drawn on a floor (its ``h`` read
    from a world's geometry): the filter creeps on below its level (FilterConfig.creep_speed)."""
    m = lattice_footprint_model(seed)
    return dataclasses.replace(m, info={**m.info, "margins": {"world": "random"}})


def enumerated_optimum(c, d, lo, hi, u, weights):
    """The exact optimum by enumeration, without the filter's row-by-row relaxation: the clipped
    command if it meets every row, else the cheapest of every row's own optimum and every crossing
    of two rows that meets them all (the optimum has one or two rows active); ``None``: none."""
    clipped = np.clip(u, lo, hi)
    if np.all(c @ clipped - d >= 0):
        return clipped
    rows = list(zip(c[:, 0].tolist(), c[:, 1].tolist(), d.tolist(), strict=True))
    tol = 1e-9 * (1.0 + float(np.abs(d).max()))
    best = _best_candidate(rows, (lo.tolist(), hi.tolist()), tuple(u), tuple(weights), tol)
    return None if best is None else np.array(best)


def union_optimum(f, x, u, lo, hi):
    """The reference optimum of the filter at ``x`` for ``u`` in the box: with "climb", the QP on
    every row; with "hold", the cheaper of that and the QP on the rear rows alone over the inputs
    that do not drive forward (``v <= min(hi, 0)``), the first on a tie. ``(u or None, rows of the
    answer's set)``."""
    c, d, _, rear = reference_rows(f, x, rears=True)
    best = enumerated_optimum(c, d, lo, hi, u, f.weights)
    if f.below_level == "climb" or lo[0] > min(hi[0], 0.0):
        return best, (c, d)
    top = np.array([min(hi[0], 0.0), hi[1]])
    back = enumerated_optimum(c[rear], d[rear], lo, top, u, f.weights)
    if back is not None and (
        best is None or f.weights @ (back - u) ** 2 < f.weights @ (best - u) ** 2 - 1e-12
    ):
        return back, (c[rear], d[rear])
    return best, (c, d)


@pytest.mark.parametrize("below", ["hold", "climb"])
@pytest.mark.parametrize(
    "model",
    [lattice_footprint_model(), FOOTPRINT, margins_lattice_model()],
    ids=["lattice", "blob", "margins"],
)
def test_the_filter_equals_a_straightforward_reference_on_random_states(model, below):
    """The fast step (window sums, rows and solve in Python floats) against rows from the full
    sums, solved by enumeration, on random states, commands and boxes; a Clarabel QP on some.
    The QP's step alone: no turn toward the way out in place of a held step."""
    f = SafetyFilter(model, config=FilterConfig(below_level=below, steer_when_held=False))
    rng = np.random.default_rng(5)
    lo_c, hi_c = model.centers.min(axis=0) - 0.5, model.centers.max(axis=0) + 0.5
    active = infeasible = 0
    for i in range(300):
        x = rng.uniform([*lo_c, -math.pi], [*hi_c, math.pi])
        u = rng.uniform(f.u_min, f.u_max)
        box = (None, None) if i % 2 else np.sort(rng.uniform(f.u_min, f.u_max, (2, 2)), axis=0)
        result = f.filter(x, u, u_min=box[0], u_max=box[1])
        c, d, h = reference_rows(f, x)
        lo = f.u_min if box[0] is None else box[0]
        hi = f.u_max if box[1] is None else box[1]
        assert result.h == pytest.approx(h, abs=1e-7)
        best, (c_in, d_in) = union_optimum(f, x, u, lo, hi)
        assert result.feasible == (best is not None)
        if best is not None:
            np.testing.assert_allclose(result.u, best, rtol=0, atol=1e-6)
        else:  # the input it returns falls short by the violation it reports
            assert result.violation == pytest.approx(max(0.0, -float(np.min(c @ result.u - d))))
        active += result.active
        infeasible += not result.feasible
        if i % 10 == 0 and result.feasible:
            status, u_qp = clarabel_qp(FilterProblem(c_in, d_in, lo, hi, u, f.weights, h))
            if status == cp.OPTIMAL and np.all(c @ u_qp - d >= -1e-7):
                cost = float(f.weights @ (result.u - u) ** 2)
                assert cost <= float(f.weights @ (u_qp - u) ** 2) + 1e-6
    assert active > 30 and infeasible > 3  # the draws reach the rows and the infeasible steps


def test_a_one_call_box_takes_arrays_lists_or_scalars_and_refuses_other_shapes():
    f = SafetyFilter(FOOTPRINT)
    x, u = np.array([0.5, 0.5, 0.3]), np.array([1.0, 1.0])
    as_array = f.filter(x, u, u_min=np.array([-0.2, -0.4]), u_max=np.array([0.8, 0.9]))
    as_list = f.filter(x, u, u_min=[-0.2, -0.4], u_max=[0.8, 0.9])
    np.testing.assert_array_equal(as_array.u, as_list.u)
    scalar = f.build(x, u, u_min=-0.3, u_max=0.7)
    assert scalar.u_min.tolist() == [-0.3, -0.3] and scalar.u_max.tolist() == [0.7, 0.7]
    with pytest.raises(InvalidConfig, match="2 entries"):
        f.filter(x, u, u_min=[0.0, 0.0, 0.0])


def _infeasible(c, d, lo=(-0.5, -1.5), hi=(1.2, 1.5), nominal=(1.0, 0.5)):
    return solve(
        FilterProblem(
            np.array(c, dtype=float),
            np.array(d, dtype=float),
            np.array(lo),
            np.array(hi),
            np.array(nominal),
            np.array([1.0, 0.02]),
            -1.0,
        )
    )


def test_with_rows_of_almost_flat_h_and_no_safe_input_the_chair_slows_instead_of_speeding():
    # Floor no run covered: h is flat at the bias, so every input falls short by about the same.
    # Scaled by each row's norm, these rows once sent the chair at full speed along the gradient.
    result = _infeasible([[1e-7, 2e-8], [-3e-8, 1e-7], [2e-8, -1e-7]], [0.4, 0.5, 0.45])
    assert not result.feasible and result.violation == pytest.approx(0.5, abs=1e-5)
    assert result.u[0] == 0.0


def test_with_no_safe_input_the_worst_row_falls_shortest_in_its_own_unit():
    # Row 0 (almost flat h) asks for v >= 2, row 1 for v <= -0.3: in h's own unit row 1 is the
    # one that matters, so the chair backs off (falling short by 0.23 at v = -0.3), where rows
    # scaled to unit norm sent it forward at full speed (0.12 short on row 0, 1.5 on row 1).
    result = _infeasible([[0.1, 0.0], [-1.0, 0.0]], [0.2, 0.3])
    assert not result.feasible
    assert result.u[0] == pytest.approx(-0.3)
    assert result.violation == pytest.approx(0.23)


# ---- below the level: do not make it worse, let it get better (FilterConfig.below_level) -----

footprint_states = st.tuples(
    st.floats(0.5, 3.5), st.floats(0.5, 3.5), st.floats(-math.pi, math.pi)
).map(np.array)


@settings(max_examples=150, deadline=None)
@given(footprint_states, st.floats(-1.5, 1.5), st.sampled_from([FOOTPRINT, MODEL]))
def test_turning_in_place_is_never_blocked(x, omega, model):
    """A round chair turning in place moves no part of itself nearer anything, so the assist
    passes any turn on the spot, in the blob (h < 0) and beside it alike."""
    f = SafetyFilter(model)
    result = f.filter(x, [0.0, omega])
    assert not result.active and result.feasible
    assert result.u.tolist() == [0.0, omega]


@settings(max_examples=100, deadline=None)
@given(footprint_states, commands, boxes)
def test_below_the_level_the_least_h_never_falls_and_a_safe_input_is_unchanged(x, u, box):
    """Holding: the filtered input meets the rows of the set it lies in (every row, or the rear
    rows for an input that does not drive forward), so at first order the least ``h`` of the
    points in use does not fall where it is below the level; standing still is always allowed;
    an input that meets them comes back unchanged."""
    f = SafetyFilter(FOOTPRINT, config=FilterConfig(braking=None))  # the box is the drawn one
    c, d, _, rear = f._constraints_rear(x)  # its own rows (the reference's: the test above)
    assert np.all(d < 0.0)  # u = 0 meets every row: there is always an input
    result = f.filter(x, u, u_min=box[0], u_max=box[1])
    assert np.all(result.u >= box[0]) and np.all(result.u <= box[1])
    if box[0][0] <= 0.0 <= box[1][0] and box[0][1] <= 0.0 <= box[1][1]:
        assert result.feasible  # zero is in the box, and zero meets every row
    if result.feasible:  # to the solver's rounding (a box that only just reaches the set)
        assert f.barrier_condition(x, result.u) >= -1e-7
        rows = (c[rear], d[rear]) if result.u[0] <= 0.0 else (c, d)
        assert np.all(rows[0] @ result.u - rows[1] >= -1e-6)
    clipped = np.clip(u, box[0], box[1])
    if f.barrier_condition(x, clipped) >= 1e-9:
        assert not result.active and result.u.tolist() == clipped.tolist()


def test_from_inside_the_red_the_chair_drives_out_and_is_not_held():
    """The chair inside the blob (h < 0 at its whole rim): driving out of it is let through as
    asked, driving further in is not cut to zero but steered or slowed toward the way that keeps
    the least h, and turning on the spot is free; climbing, every input fell short there."""
    f = SafetyFilter(FOOTPRINT)
    x = np.array([2.0, 1.6, -math.pi / 2])  # below the blob's middle, facing away from it
    assert f.filter(x, [0.0, 0.0]).h < 0.0
    out = f.filter(x, [0.6, 0.0])
    assert out.feasible and not out.active and out.u.tolist() == [0.6, 0.0]
    inward = f.filter(np.array([2.0, 1.6, math.pi / 2]), [0.6, 0.0])
    assert inward.feasible and inward.active and 0.0 < inward.u[0] < 0.6
    climbing = SafetyFilter(FOOTPRINT, config=CLIMB).filter(np.array([2.0, 2.0, 0.0]), [0.6, 0.0])
    assert not climbing.feasible


# one round patch of low h, so that a chair on its axis meets it exactly symmetrically
ROUND_PATCH = SafetyModel(
    sigma=0.6,
    centers=[[2.0, 2.0]],
    theta=[-3.0],
    bias=1.0,
    dynamics="unicycle",
    barrier=BarrierPoints.footprint(UNICYCLE, 8),
)
NO_STEER = FilterConfig(steer_when_held=False)


@pytest.mark.parametrize("backend", ["auto", "python"])
def test_held_straight_ahead_the_chair_turns_toward_the_way_out(backend):
    """On the patch's axis the points carried ahead ask opposite turns: the QP's step holds a
    straight command (``u = 0``), and ``steer_when_held`` turns the chair on the spot at half its
    fastest turn toward the way out (a tie to the left)."""
    x = np.array([0.3, 2.0, 0.0])
    held = SafetyFilter(ROUND_PATCH, config=NO_STEER, backend=backend).filter(x, [0.6, 0.0])
    assert held.h >= 0.0 and held.active and held.steered is None
    np.testing.assert_allclose(held.u, [0.0, 0.0], atol=1e-6)  # HOLD_SLACK
    f = SafetyFilter(ROUND_PATCH, backend=backend)
    turned = f.filter(x, [0.6, 0.0])
    assert turned.steered == "left" == f.way_out(x).move
    assert turned.active and turned.feasible
    np.testing.assert_allclose(turned.u, [0.0, 0.5 * f.u_max[1]], atol=1e-9)
    np.testing.assert_array_equal(turned.u_nominal, [0.6, 0.0])


@pytest.mark.parametrize("asked", [(0.6, 0.5), (0.6, -0.3), (0.0, 0.8), (-0.3, 0.0)])
def test_a_persons_own_turn_or_reverse_is_never_replaced_by_the_assists_turn(asked):
    x = np.array([0.3, 2.0, 0.0])
    steering = SafetyFilter(ROUND_PATCH).filter(x, asked)
    plain = SafetyFilter(ROUND_PATCH, config=NO_STEER).filter(x, asked)
    assert steering.steered is None
    np.testing.assert_array_equal(steering.u, plain.u)


def test_a_chair_held_in_place_looks_for_its_way_out_once_not_every_step(monkeypatch):
    import casl.filter.safety_filter as module

    calls = []
    search = module.way_out
    monkeypatch.setattr(module, "way_out", lambda f, x: calls.append(x) or search(f, x))
    f = SafetyFilter(ROUND_PATCH)
    x = np.array([0.3, 2.0, 0.0])
    first = f.filter(x, [0.6, 0.0])
    again = f.filter(x + [0.002, 0.0, 0.01], [0.6, 0.0])  # 2 mm and 0.6 degrees on
    assert len(calls) == 1 and first.steered == again.steered == "left"
    f.filter(x + [0.0, 0.02, 0.0], [0.6, 0.0])  # 2 cm aside: looked for again
    assert len(calls) == 2


def test_in_the_red_the_assist_does_not_turn_the_chair_for_the_person():
    """Below 0 the front rim's rows bind nothing, so a way out found there is unguarded."""
    x = np.array([0.5, 2.0, 0.0])
    result = SafetyFilter(ROUND_PATCH).filter(x, [0.6, 0.0])
    assert result.h < 0.0 and result.steered is None


def _drive_at(f: SafetyFilter, goal, x, *, seconds=30.0, dt=0.02):
    """A driver flat out (half speed) for ``goal``, turning toward it: the time it got 1.5 m past
    the patch's middle (None: never), the least h on the way, and the longest time [s] it stood
    still (neither driving nor turning)."""
    from casl.assessment.evaluation import reckless_command
    from casl.simulation.sim import WheelchairConfig

    cfg, least, still, longest = WheelchairConfig(), math.inf, 0.0, 0.0
    for k in range(int(seconds / dt)):
        u = f.filter(x, reckless_command(x, goal, cfg) * [0.5, 1.0]).u
        x = x + dt * np.array([u[0] * math.cos(x[2]), u[0] * math.sin(x[2]), u[1]])
        least = min(least, f.filter(x, [0.0, 0.0]).h)
        still = still + dt if abs(u[0]) < 0.05 and abs(u[1]) < 0.05 else 0.0
        longest = max(longest, still)
        if x[0] > 3.5:
            return k * dt, least, longest
    return None, least, longest


def test_driving_straight_at_a_round_patch_gets_round_it_only_with_the_assists_turn():
    """Straight at the patch's middle, the least change to the command is to stand still. How
    long the chair then stands depends on rounding alone (the compiled step keeps the two sides
    equal to the bit, for all 30 s; the Python step's sums tip it to one side after some 4 s):
    at least 2 s, either way. With the assist's turn it never stands still and gets round."""
    goal, start = np.array([4.0, 2.0]), np.array([0.0, 2.0, 0.0])
    _, _, stood = _drive_at(SafetyFilter(ROUND_PATCH, config=NO_STEER), goal, start)
    assert stood >= 2.0  # held in front of it
    passed, least, stood = _drive_at(SafetyFilter(ROUND_PATCH), goal, start)
    assert passed is not None and passed < 15.0 and least >= 0.0 and stood == 0.0


def blob_model_nd(d, *, seed=0):
    """``blob_model``'s shape in ``R^d``: h < 0 round (2, ..., 2), ripples elsewhere."""
    rng = np.random.default_rng(seed)
    centers = np.vstack([np.full((1, d), 2.0), rng.uniform(0.0, 4.0, (80, d))])
    theta = np.concatenate([[-3.0], rng.normal(0.0, 0.3, 80)])
    params = {"u_min": [-1.0] * d, "u_max": [1.0] * d}
    return SafetyModel(sigma=0.6, centers=centers, theta=theta, bias=0.5, dynamics_params=params)


@pytest.mark.parametrize("d", [3, 6])
def test_n_dimensional_single_integrator_filter_agrees_with_a_clarabel_qp(d):
    model = blob_model_nd(d)
    f = SafetyFilter(model)
    rng = np.random.default_rng(d)
    active = 0
    for _ in range(40):
        x = 2.0 + rng.uniform(-1.2, 1.2, d)
        nominal = rng.uniform(-1.5, 1.5, d)
        result = f.filter(x, nominal)
        problem = f.build(x, nominal)
        status, u = clarabel_qp(problem)
        if result.feasible:
            assert status == "optimal"
            np.testing.assert_allclose(result.u, u, atol=1e-4)
            assert f.barrier_condition(x, result.u) >= -1e-7
        active += result.active
    assert active >= 5  # the blob binds on some of the draws, so the rows were exercised


def test_n_dimensional_filter_refuses_a_state_of_another_dimension():
    f = SafetyFilter(blob_model_nd(3))
    with pytest.raises(InvalidConfig, match="3 entries"):
        f.filter(np.zeros(2), np.zeros(3))


@pytest.mark.parametrize("below", ["hold", "climb"])
@pytest.mark.parametrize("backend", ["auto", "python"])
def test_a_held_step_keeps_h_at_the_next_sample(paper_fit, backend, below):
    """With ``FilterConfig.dt`` the single integrator's input, held for ``dt``, ends where ``h``
    at every barrier point has fallen no more than its row allows over the step (and never
    less than not at all): ``h(x + dt u) >= h(x) + dt min(d, 0)``; steps the linear rows alone
    would let overshoot are cut."""
    model = paper_fit.model
    dt = 0.2
    f = SafetyFilter(model, config=FilterConfig(dt=dt, below_level=below), backend=backend)
    plain = SafetyFilter(model, config=FilterConfig(below_level=below), backend=backend)
    rng = np.random.default_rng(0)
    cut = 0
    for _ in range(400):
        x = rng.uniform(0.0, 1.0, 2)
        nominal = rng.uniform(-1.0, 1.0, 2)
        result = f.filter(x, nominal)
        d = f.build(x, nominal).d
        h_now = model.h(x[None])[0]
        assert model.h((x + dt * result.u)[None])[0] >= h_now + dt * min(d[0], 0.0) - 1e-6
        free = plain.filter(x, nominal)
        if not np.allclose(result.u, free.u):
            cut += 1
            assert result.active
            assert np.linalg.norm(result.u) < np.linalg.norm(free.u)  # a fraction of it
    assert cut >= 10


def test_the_sampled_check_is_refused_where_the_held_step_is_not_x_plus_dt_u():
    with pytest.raises(InvalidConfig, match="planar single integrator"):
        SafetyFilter(FOOTPRINT, config=FilterConfig(dt=0.1))
    with pytest.raises(InvalidConfig, match="planar single integrator"):
        SafetyFilter(blob_model_nd(3), config=FilterConfig(dt=0.1))


@pytest.fixture(scope="module")
def cautious_person():
    """The margins model of a person who keeps 0.5 m from everything and rated every closer
    pass too close (paper's runs, :func:`casl.simulation.drivers.person_dataset`): its level
    lies at 0.5 m of clearance, its ``h = 0`` near 0.1 m; doorway's door leaves 0.15 m a side."""
    import casl
    from casl.simulation.drivers import person_dataset

    runs = person_dataset(casl.World.load("paper"), 0.5, n_runs=8)
    config = casl.fit_config_for(runs, overrides={"space": "margins"}).config
    return casl.fit(runs, config).model


def forward_through_doorways_door(model, config: FilterConfig, seconds: float = 40.0):
    """Forward alone, straight at doorway's door along its axis; the steps the assist took."""
    import casl

    world = casl.World.load("doorway")
    f = SafetyFilter(model, world=world, config=config)
    sim = casl.Simulator(world, dt=0.05, time_limit=seconds)
    sim.reset(casl.Pose(x=2.4, y=3.0, heading=0.0))
    steps = []
    while not sim.done:
        x = sim.state.copy()
        result = f.filter(x, np.array([0.72, 0.0]))
        steps.append((x, result, f._footprint_table(x)))
        sim.step(result.u)
    return sim, f, steps


def test_below_a_margins_models_level_forward_creeps_through_a_door_narrower_than_the_margin(
    cautious_person,
):
    """Issue 25: the door is narrower than the person's comfortable margin but wider than their
    ``h = 0`` (passes that close succeeded). The assist lets the chair on through it slowly:
    where driving forward lowers a point's ``h`` below the level, no faster than the creep speed,
    and never across ``h = 0``; it is not taken for held and turned away from the door."""
    config = FilterConfig()
    sim, f, steps = forward_through_doorways_door(cautious_person, config)
    assert f.level > 0.3 and cautious_person.clearance_at(f.level) > 0.4  # the door is below it
    assert sim.outcome == "goal" and sim.min_clearance > 0.0
    assert min(r.h for _, r, _ in steps) > -0.01
    assert not any(r.steered for _, r, _ in steps)
    crept = 0
    for _x, result, (table, kinds) in steps:
        below = [
            c0
            for (c0, _c1, h), kind in zip(table, kinds, strict=True)
            if kind == CARRIED and 0.0 < h + f._bias < f.level and c0 < 0.0
        ]
        if below and result.u[1] == 0.0:  # each row: c0 v >= -creep |c0| - HOLD_SLACK
            assert result.u[0] <= config.creep_speed + HOLD_SLACK / max(map(abs, below)) + 1e-12
            crept += result.u[0] > 0.05
    assert crept > 20  # it went on, through the door, at a creep


def test_with_no_creep_the_margins_assist_holds_the_chair_short_of_the_door(cautious_person):
    """``creep_speed=None`` is the rule before: below the level ``h`` may not fall, and the
    chair stands in front of a door narrower than the person's margin."""
    sim, _, _ = forward_through_doorways_door(
        cautious_person, FilterConfig(creep_speed=None), seconds=30.0
    )
    assert sim.outcome == "timeout" and sim.state[0] < 3.6


def test_a_positional_model_keeps_the_hold_below_its_level_whatever_the_creep_speed():
    """Low ``h`` on a positional floor is floor nobody drove, not a margin: the creep is for
    margins models only, so the setting changes no step of a positional filter."""
    model = lattice_footprint_model()
    a = SafetyFilter(model, config=FilterConfig(creep_speed=0.3))
    b = SafetyFilter(model, config=FilterConfig(creep_speed=None))
    rng = np.random.default_rng(2)
    lo, hi = model.centers.min(axis=0) - 0.5, model.centers.max(axis=0) + 0.5
    for _ in range(200):
        x = rng.uniform([*lo, -math.pi], [*hi, math.pi])
        u = rng.uniform(a.u_min, a.u_max)
        assert a.filter(x, u).u.tolist() == b.filter(x, u).u.tolist()
