import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from casl.core.errors import InvalidConfig, InvalidDemonstration, SimulationDone
from casl.data.world import Pose, World
from casl.simulation.sim import Simulator, WheelchairConfig


def make_world(obstacles=(), goal=((9.0, 2.0), 0.5), bounds=(0.0, 10.0, 0.0, 4.0)):
    return World.from_json_dict(
        {
            "format": "casl.world/v1",
            "name": "test",
            "bounds": list(bounds),
            "obstacles": list(obstacles),
            "starts": [{"x": 1.0, "y": 2.0, "heading": 0.0}],
            "goal": {"center": list(goal[0]), "radius": goal[1]},
        }
    )


def drive(sim, command, max_steps=10_000):
    results = []
    while not sim.done and len(results) < max_steps:
        results.append(sim.step(command))
    return results


def test_head_on_collision_stops_exactly_at_contact():
    world = make_world([{"kind": "circle", "center": [5.0, 2.0], "radius": 1.0}])
    sim = Simulator(world)
    results = drive(sim, (1.2, 0.0))
    assert sim.outcome == "collision" and results[-1].collided and results[-1].done
    assert sim.state[0] == pytest.approx(5.0 - 1.0 - 0.35, abs=1e-8)
    assert 0.0 <= results[-1].clearance <= 1e-9
    assert np.all(sim.velocity == 0.0)
    assert results[-1].t < len(results) * sim.dt  # the last step was cut short


def test_fast_step_does_not_tunnel_through_a_thin_wall():
    world = make_world(
        [{"kind": "wall", "start": [2.6, 0.0], "end": [2.6, 4.0], "thickness": 0.02}]
    )
    sim = Simulator(world, WheelchairConfig(accel=100.0), dt=1.0)
    sim.reset(Pose(x=1.9, y=2.0, heading=0.0))
    result = sim.step((1.2, 0.0))
    assert result.collided
    assert sim.state[0] == pytest.approx(2.59 - 0.35, abs=1e-8)


def test_turning_into_an_obstacle_ends_on_its_boundary():
    world = make_world(
        [{"kind": "rectangle", "center": [4.0, 3.2], "size": [3.0, 0.6], "angle": 0.2}]
    )
    sim = Simulator(world)
    drive(sim, (1.0, 0.6))
    assert sim.outcome == "collision"
    assert 0.0 <= world.obstacle_distance(sim.state[None, :2], 0.35)[0] <= 1e-9


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-1.0, 2.0), st.floats(-3.0, 3.0)), min_size=1, max_size=8),
    st.floats(-math.pi, math.pi),
)
def test_the_chair_is_never_inside_an_obstacle(commands, heading):
    world = World.load("cluttered")
    sim = Simulator(world)
    sim.reset(Pose(x=0.8, y=0.8, heading=heading))
    for command in commands:
        for _ in range(60):
            if sim.done:
                break
            result = sim.step(command)
            assert result.clearance >= 0.0
    states, _ = sim.trajectory()
    assert np.all(world.obstacle_distance(states[:, :2], 0.35) >= 0.0)


def test_command_is_clipped_to_the_box_and_the_acceleration_limits():
    sim = Simulator(make_world(bounds=(-20.0, 20.0, -20.0, 20.0)))
    sim.reset(Pose(x=0.0, y=0.0))
    first = sim.step((5.0, -5.0))
    assert first.u_applied == pytest.approx([1.5 * 0.02, -5.0 * 0.02])
    for _ in range(200):
        last = sim.step((5.0, -5.0))
    assert last.u_applied == pytest.approx([1.2, -1.5])
    lo, hi = sim.input_bounds()
    assert lo == pytest.approx([1.2 - 0.03, -1.5]) and hi == pytest.approx([1.2, -1.5 + 0.1])


def test_clock_is_fixed_step_and_runs_are_deterministic():
    runs = []
    for _ in range(2):
        sim = Simulator(World.load("paper"), dt=0.05)
        for k in range(40):
            sim.step((1.0, math.sin(k / 5)))
        runs.append(sim.trajectory())
        assert sim.t == pytest.approx(40 * 0.05)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_reaching_the_goal_ends_the_run():
    sim = Simulator(make_world())
    results = drive(sim, (1.2, 0.0))
    assert sim.outcome == "goal" and results[-1].reached_goal
    assert np.hypot(sim.state[0] - 9.0, sim.state[1] - 2.0) <= 0.5
    with pytest.raises(SimulationDone, match="reset"):
        sim.step((1.0, 0.0))
    sim.reset()
    assert sim.t == 0.0 and not sim.done and sim.outcome is None


def test_time_limit_ends_the_run_as_timed_out_not_as_a_success():
    sim = Simulator(make_world(), time_limit=1.0)
    results = drive(sim, (0.0, 1.0))
    assert len(results) == 50 and sim.done and results[-1].done and sim.outcome == "timeout"
    assert not results[-1].reached_goal and not results[-1].collided
    with pytest.raises(SimulationDone, match=r"\(timeout\)"):
        sim.step((0.0, 1.0))
    demo = sim.to_demonstration("held")
    assert demo.outcome == "timeout" and demo.metadata["duration"] == pytest.approx(1.0)
    sim.reset()
    assert sim.outcome is None and not sim.done


def test_start_inside_an_obstacle_is_refused():
    sim = Simulator(make_world([{"kind": "circle", "center": [5.0, 2.0], "radius": 1.0}]))
    with pytest.raises(InvalidConfig, match="inside an obstacle"):
        sim.reset(Pose(x=4.0, y=2.0))
    with pytest.raises(InvalidConfig):
        sim.reset(3)


def test_failed_run_becomes_a_failure_demonstration_ending_on_the_boundary():
    world = make_world([{"kind": "circle", "center": [5.0, 2.0], "radius": 1.0}])
    sim = Simulator(world)
    drive(sim, (1.2, 0.0))
    demo = sim.to_demonstration("crash", style="test")
    assert demo.label == "failure" and demo.reward == -0.5 and demo.outcome == "collision"
    assert (
        demo.states.shape[1] == 3
        and demo.controls.shape[1] == 2
        and len(demo) == len(demo.controls)
    )
    assert demo.states[-1, 0] == pytest.approx(3.65, abs=1e-8)
    assert demo.metadata["style"] == "test" and demo.metadata["world"] == "test"
    assert demo.dt == sim.dt


def test_successful_run_gets_the_clearance_reward():
    world = make_world([{"kind": "circle", "center": [5.0, 0.0], "radius": 1.0}])
    sim = Simulator(world)
    drive(sim, (1.2, 0.0))
    demo = sim.to_demonstration("pass")
    clearance = min(2.0 - 1.0 - 0.35, 4.0 - 2.0 - 0.35)
    assert sim.min_clearance == pytest.approx(clearance, abs=1e-9)
    assert demo.label == "safe" and demo.reward == pytest.approx(5 * clearance)
    ranked = sim.to_demonstration("ranked", reward=0.3, label="semisafe")
    assert ranked.reward == 0.3 and ranked.label == "semisafe"


def test_a_run_without_steps_cannot_be_saved():
    with pytest.raises(InvalidDemonstration, match="at least one step"):
        Simulator(make_world()).to_demonstration("empty")


def test_step_many_gives_each_simulator_exactly_its_own_step():
    """Chairs in two worlds, one driving into a wall (the exact contact path), one reaching the
    goal, one turning in place: the batched step and one step() each agree bit for bit."""
    from casl.simulation.sim import step_many

    wall = make_world([{"kind": "circle", "center": [3.0, 2.0], "radius": 0.5}])
    open_floor = make_world(goal=((2.5, 2.0), 0.5))
    starts = [
        (wall, (1.2, 0.0)),
        (open_floor, (1.2, 0.0)),
        (wall, (0.0, 1.5)),
        (wall, (-0.5, -1.0)),
    ]
    batched = [Simulator(w) for w, _ in starts]
    serial = [Simulator(w) for w, _ in starts]
    for _ in range(400):
        live = [i for i, s in enumerate(batched) if not s.done]
        if not live:
            break
        got = step_many([batched[i] for i in live], [starts[i][1] for i in live])
        want = [serial[i].step(starts[i][1]) for i in live]
        for a, b in zip(got, want, strict=True):
            assert a.state.tobytes() == b.state.tobytes()
            assert (a.t, a.clearance, a.collided, a.reached_goal, a.done) == (
                b.t,
                b.clearance,
                b.collided,
                b.reached_goal,
                b.done,
            )
    assert [s.outcome for s in batched] == [s.outcome for s in serial]
    assert {"collision", "goal"} <= {s.outcome for s in batched}
    for a, b in zip(batched, serial, strict=True):
        for x, y in zip(a.trajectory(), b.trajectory(), strict=True):
            assert x.tobytes() == y.tobytes()


def test_step_many_refuses_a_finished_run_before_moving_any_chair():
    from casl.simulation.sim import step_many

    world = make_world([{"kind": "circle", "center": [2.0, 2.0], "radius": 0.3}])
    crashed, other = Simulator(world), Simulator(world)
    drive(crashed, (1.2, 0.0))
    before = other.state
    with pytest.raises(SimulationDone):
        step_many([other, crashed], [(1.0, 0.0), (1.0, 0.0)])
    assert other.state.tobytes() == before.tobytes() and other.t == 0.0
