"""The single integrator's drivers on the two-obstacle scene: the assist stops every repeat when it
knows the period its input is held for, and still takes a reckless driver to the goal."""

import numpy as np
import pytest

import casl
from casl.assessment.point_drivers import (
    flat_out,
    point_reckless,
    point_repeats,
    segment_clearance,
)
from casl.core.errors import InvalidConfig
from casl.core.model import SafetyModel
from casl.filter import FilterConfig, SafetyFilter
from casl.simulation.scenarios import two_obstacle_dataset, two_obstacle_scenarios

OBSTACLES = [(s.obstacle_center, s.obstacle_radius) for s in two_obstacle_scenarios()]


@pytest.fixture(scope="module", params=[0, 1])
def scene(request):
    data = two_obstacle_dataset(seed=request.param)
    return data, casl.fit(data).model


def test_the_two_obstacle_scene_has_failures_at_both_obstacles(scene):
    data, _ = scene
    contacts = np.array([d.states[-1] for d in data.failures])
    for centre, radius in OBSTACLES:
        near = np.abs(np.hypot(*(contacts - centre).T) - radius) < 1e-9
        assert near.sum() >= 3


@pytest.mark.parametrize("dt", [0.1, 0.2])
def test_the_assist_stops_every_repeat_on_the_two_obstacle_scene(scene, dt):
    data, model = scene
    f = SafetyFilter(model, config=FilterConfig(dt=dt))
    report = point_repeats(f, data, OBSTACLES, dt=dt)
    assert report.episodes == 3 * len(data.failures) == 36
    assert report.collisions == report.repeat_collisions == 0
    assert report.min_clearance > 0.0


def test_a_condition_kept_in_continuous_time_only_lets_long_steps_through(scene):
    """The cause: held 0.2 s at the box's full speed a step is 0.2-0.3 m, more than a kernel
    width, and ``h`` at the next sample is far from its linearisation."""
    data, model = scene
    report = point_repeats(SafetyFilter(model), data, OBSTACLES, dt=0.2)
    assert report.repeat_collisions > 0


@pytest.mark.parametrize("dt", [0.1, 0.2])
def test_told_the_period_the_assist_takes_a_reckless_driver_to_each_goal(scene, dt):
    """The sampled-data check cuts an input to a fraction of itself, never more: flat out for
    the goal from every start of both obstacles, it still gets there, and touches nothing."""
    _, model = scene
    f = SafetyFilter(model, config=FilterConfig(dt=dt))
    for sc in two_obstacle_scenarios():
        report = point_reckless(f, np.array(sc.starts), sc.goal, OBSTACLES, dt=dt)
        assert report.collisions == 0
        assert report.goals == report.episodes == len(sc.starts)


def test_a_segment_through_an_obstacle_is_a_collision_though_both_ends_are_clear():
    obstacles = [((1.0, 0.0), 0.1)]
    x, step = np.array([0.8, 0.0]), np.array([0.4, 0.0])
    assert segment_clearance(x, np.zeros(2), obstacles) == pytest.approx(0.1)
    assert segment_clearance(x + step, np.zeros(2), obstacles) == pytest.approx(0.1)
    assert segment_clearance(x, step, obstacles) == pytest.approx(-0.1)


def test_flat_out_is_the_fastest_input_of_the_box_toward_the_target():
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    np.testing.assert_allclose(flat_out(np.zeros(2), np.array([2.0, 1.0]), lo, hi), [1.0, 0.5])
    np.testing.assert_allclose(flat_out(np.zeros(2), np.array([-1.0, -3.0]), lo, hi), [-1 / 3, -1])
    assert not flat_out(np.ones(2), np.ones(2), lo, hi).any()
    near = flat_out(np.zeros(2), np.array([0.05, 0.0]), lo, hi, arrive_in=0.1)
    np.testing.assert_allclose(near, [0.5, 0.0])  # never past the target in one step


def test_the_driver_refuses_other_dynamics_and_a_bad_period(scene):
    data, model = scene
    with pytest.raises(InvalidConfig, match="positive"):
        point_repeats(SafetyFilter(model), data, OBSTACLES, dt=0.0)
    chair = SafetyModel(sigma=0.4, centers=[[0.0, 0.0]], theta=[1.0], bias=0.5, dynamics="unicycle")
    with pytest.raises(InvalidConfig, match="planar single integrator"):
        point_repeats(SafetyFilter(chair), data, OBSTACLES, dt=0.1)
    with pytest.raises(InvalidConfig, match="planar single integrator"):
        point_reckless(SafetyFilter(chair), np.zeros((1, 2)), (1.0, 1.0), OBSTACLES, dt=0.1)
