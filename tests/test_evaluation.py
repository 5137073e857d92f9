import json
import math

import numpy as np
import pytest

from casl.assessment.evaluation import (
    evaluate,
    failures_in,
    failures_of,
    random_starts,
    reckless_command,
    run_episode,
)
from casl.cli import main
from casl.core.errors import InvalidConfig
from casl.core.model import SafetyModel
from casl.data.world import Pose, World
from casl.filter import FilterConfig, SafetyFilter, available_backends
from casl.learner import fit
from casl.simulation.drivers import scripted_dataset
from casl.simulation.sim import Simulator, WheelchairConfig


def constant_model(value):
    """h = value everywhere (one centre with zero weight)."""
    return SafetyModel(
        sigma=1.0,
        centers=[[0.0, 0.0]],
        theta=[0.0],
        bias=value,
        dynamics="unicycle",
        dynamics_params={"lookahead": 0.3},
    )


@pytest.fixture(scope="module")
def paper_model():
    world = World.load("paper")
    dataset = scripted_dataset(world, n_runs=24, seed=0)
    return fit(dataset).model  # the defaults every entry point uses


def test_reckless_driver_goes_flat_out_for_the_goal():
    config = WheelchairConfig()
    goal = np.array([5.0, 0.0])
    assert reckless_command(np.array([0.0, 0.0, 0.0]), goal, config) == pytest.approx([1.2, 0.0])
    v, omega = reckless_command(np.array([0.0, 0.0, 0.3]), goal, config)
    assert v == 1.2 and omega < 0
    v, omega = reckless_command(np.array([0.0, 0.0, math.pi]), goal, config)
    assert v == 0.0 and abs(omega) == 1.5


def test_random_starts_are_reproducible_and_clear_of_everything():
    world = World.load("doorway")
    a = random_starts(world, 20, np.random.default_rng(4))
    b = random_starts(world, 20, np.random.default_rng(4))
    assert a == b
    points = np.array([[p.x, p.y] for p in a])
    assert np.all(world.obstacle_distance(points, 0.35) >= 0.05)


def test_a_model_that_sees_no_danger_changes_nothing_but_the_top_speed():
    world, unlimited = World.load("paper"), FilterConfig(braking=None)
    report = evaluate(constant_model(10.0), world, episodes=6, seed=1, filter_config=unlimited)
    assert report.filtered.mean_intervention == 0.0 and report.filtered.infeasible_rate == 0.0
    assert report.filtered.collision_rate == report.unfiltered.collision_rate > 0
    assert report.filtered.latency_p99_us is not None and report.unfiltered.latency_p99_us is None
    limited = evaluate(constant_model(10.0), world, episodes=6, seed=1).filtered
    assert limited.corrected_share == 0.0 and limited.mean_intervention > 0  # 1.2 -> 0.95 m/s


def test_a_model_that_sees_danger_everywhere_stops_the_chair_and_says_the_filter_was_infeasible():
    """Asked to climb back where h is below the level everywhere (FilterConfig below_level
    "climb"), the assist can meet nothing and stops the chair."""
    climb = FilterConfig(below_level="climb")
    report = evaluate(
        constant_model(-1.0),
        World.load("paper"),
        episodes=3,
        seed=1,
        time_limit=3.0,
        filter_config=climb,
    )
    assert report.filtered.collision_rate == 0.0 and report.filtered.goal_rate == 0.0
    assert report.filtered.timeout_rate == 1.0
    assert report.filtered.infeasible_rate > 0.9
    assert report.filtered.mean_intervention > 0


def test_where_h_is_flat_below_the_level_the_holding_assist_lets_the_chair_drive():
    """The default ("hold": below the level h may not fall) on a flat h: no input makes it
    worse, so every command goes through and no step is infeasible."""
    report = evaluate(constant_model(-1.0), World.load("paper"), episodes=3, seed=1, time_limit=3.0)
    assert report.filtered.infeasible_rate == 0.0 and report.filtered.corrected_share == 0.0


def test_filter_on_a_model_learned_from_scripted_runs_prevents_repeat_collisions(paper_model):
    report = evaluate(paper_model, World.load("paper"), episodes=10, seed=0)
    assert report.unfiltered.collision_rate >= 0.5
    assert report.filtered.collision_rate == 0.0
    assert report.filtered.goal_rate >= 0.9
    assert report.filtered.min_clearance >= 0.0
    assert 0 < report.filtered.mean_intervention
    assert "collisions" in report.format()


@pytest.fixture(scope="module")
def doorway_model():
    return fit(scripted_dataset(World.load("doorway"), n_runs=12, seed=0)).model


def test_the_assist_lets_the_chair_into_the_goal_the_runs_reached_at_the_apps_speed(doorway_model):
    """At the app's default top speed (0.6 of the fastest) the assisted chair reaches doorway's
    goal; it used to stop 0.1 m short of it, and reached it only flat out, too fast to brake."""
    world = World.load("doorway")
    sim = Simulator(world, WheelchairConfig(), time_limit=30.0)
    assist = SafetyFilter(doorway_model)
    sim.reset(1)  # (1, 3), facing the door and the goal behind it
    while not sim.done:
        lo, hi = sim.input_bounds()
        asked = np.array([0.6 * 1.2, 0.0])
        sim.step(assist.filter(sim.state, asked, u_min=lo, u_max=hi).u)
    assert sim.outcome == "goal"


@pytest.mark.parametrize("below", ["hold", "climb"])
@pytest.mark.parametrize("fraction", [0.6, 1.0])
def test_four_left_taps_then_forward_at_the_doorway_touch_no_door_frame(
    doorway_model, below, fraction
):
    """Issue 26: from doorway's start 2 (the app numbers from 1: index 1, facing the door) the
    person tapped Left 4 times and held Forward, with the assist on. The keys as the app maps them
    (a J tap latches a turn of 0.8 of the fastest for 0.15 s; I: forward at the Top speed slider's
    0.6 of the fastest, or flat out), in the app's 50 Hz step: the chair goes through the door
    without touching either frame."""
    world = World.load("doorway")
    cfg = WheelchairConfig()
    sim = Simulator(world, cfg, dt=0.02, time_limit=40.0)
    assist = SafetyFilter(doorway_model, config=FilterConfig(below_level=below))
    sim.reset(1)
    taps = [0.3 * i for i in range(4)]  # a tap every 0.3 s
    while not sim.done:
        t = sim.t
        turning = any(start <= t + 1e-9 < start + 0.15 for start in taps)
        if turning:
            asked = np.array([0.0, 0.8 * cfg.omega_max])
        elif t < 1.2:
            asked = np.zeros(2)
        else:
            asked = np.array([fraction * cfg.v_max, 0.0])
        lo, hi = sim.input_bounds()
        sim.step(assist.filter(sim.state, asked, u_min=lo, u_max=hi).u)
    assert sim.outcome == "goal" and sim.min_clearance > 0.0


def test_the_reckless_driver_aimed_past_papers_obstacle_is_turned_round_it_not_held():
    """``casl evaluate`` on paper, seed 1 (data and starts, #5): the goal lies straight past the
    obstacle, whose pessimistic rim of low h the chair meets on its axis. The points carried ahead
    ask opposite turns and the QP's step holds the straight command: 13 of 100 episodes stood
    60 s there. Turned toward the way out (``FilterConfig.steer_when_held``) it gets round."""
    model = fit(scripted_dataset(World.load("paper"), n_runs=12, seed=1)).model
    sim = Simulator(World.load("paper"), WheelchairConfig(), dt=0.02, time_limit=30.0)
    start = Pose(x=1.99, y=0.935, heading=0.81)
    held = run_episode(
        sim, start, safety_filter=SafetyFilter(model, config=FilterConfig(steer_when_held=False))
    )
    assert held.outcome == "timeout"
    steered = run_episode(sim, start, safety_filter=SafetyFilter(model))
    assert steered.outcome == "goal" and steered.min_clearance > 0.0


@pytest.fixture(scope="module")
def doorway_seed1_model():
    return fit(scripted_dataset(World.load("doorway"), n_runs=12, seed=1)).model


@pytest.mark.parametrize("front_level", [None, 0.0])
def test_the_repeat_driver_turning_round_the_door_frames_end_touches_nothing(
    doorway_seed1_model, front_level
):
    """Issue 26: a repeat episode of ``casl evaluate`` on doorway (seed 1 data and starts, #3),
    flat out at the crash on the lower frame's near face. Through the door, the chair turns in
    place to face the frame's end and then drives forward while turning: the points carried
    ahead, already below the level there, slide along the frame with their ``h`` held, and the
    chair's own front rim, between them and the axle, went into the frame's end. The rows on
    the chair's own front rim (``FilterConfig.front_level``, the default 0) stop it."""
    sim = Simulator(World.load("doorway"), WheelchairConfig(), dt=0.02, time_limit=20.0)
    start = Pose(x=1.9876583, y=1.5432406, heading=0.4186895)
    target = np.array([3.925, 2.4053607])
    assist = SafetyFilter(doorway_seed1_model, config=FilterConfig(front_level=front_level))
    episode = run_episode(sim, start, target=target, safety_filter=assist)
    if front_level is None:  # the failure: the frame's end, with the assist on
        assert episode.outcome == "collision"
        assert episode.contact == pytest.approx((4.075, 2.5), abs=1e-6)
    else:
        assert episode.outcome == "timeout" and episode.min_clearance > 0.0


# A person on the keys at the top of the speed slider (speed, turn; from t seconds): forward-right
# into the middle of doorway's room, forward, forward-left, reverse, a sharp right, forward.
KEYS = [(0.0, (1.2, -0.6)), (1.92, (1.2, 0.0)), (3.58, (1.2, 0.6)), (5.48, (1.2, 0.0))]
KEYS += [(7.26, (-0.5, 0.0)), (9.62, (1.2, -1.2)), (11.78, (1.2, 0.0))]


def _drive_keys(model, config):
    """The chair's footprint's least h over the run, and how far it moved after its first 3 s."""
    world, points = World.load("doorway"), model.points
    assist = SafetyFilter(model, config=config)
    sim = Simulator(world, WheelchairConfig(), time_limit=14.0)
    sim.reset(1)
    rim, path = [], []
    while not sim.done:
        asked = [command for t, command in KEYS if t <= sim.t + 1e-9][-1]
        lo, hi = sim.input_bounds()
        footprint = points.points(model.dynamics_model(), sim.state[None])[0][points.learned]
        rim.append(model.h(footprint).min())
        path.append(sim.state[:2].copy())
        sim.step(assist.filter(sim.state, np.array(asked), u_min=lo, u_max=hi).u)
    after = np.array(path)[int(3.0 / sim.dt) :]
    return min(rim), float(np.sum(np.hypot(*np.diff(after, axis=0).T)))


def test_flat_out_the_assist_brakes_in_time_and_never_freezes_the_chair(doorway_model):
    """Driven at 1.2 m/s the chair cannot stop within the 0.3 m the assist reads ahead: without
    the top speed its footprint runs into the learned unsafe set (on the doorway model of the
    time, fitted with narrow frontier centres, it then stood still for good, no input meeting the
    rows, whatever the person pressed). The assist's top speed is what it can brake from."""
    # the failure, without the rows on the chair's own front rim too (they alone keep it at h 0.008)
    low, _ = _drive_keys(doorway_model, FilterConfig(braking=None, front_level=None))
    assert low < 0.0  # the failure: the footprint inside {h < 0}
    low, moved = _drive_keys(doorway_model, FilterConfig())
    assert low > 0.15 and moved > 2.0


def test_a_chair_started_with_its_side_on_floor_the_fit_calls_unsafe_drives_out(doorway_model):
    """Beside doorway's start 1 the chair's left rim lies at h -0.5, on floor no run covered. Its
    row asked h to climb there faster than any input can (the gradient lies across the heading),
    and the filter's fallback held the chair at the start for the whole episode. A rim point of
    the footprint guards reversing only: below the level it forbids backing, and asks no climb."""
    sim = Simulator(World.load("doorway"), WheelchairConfig(), dt=0.02, time_limit=30.0)
    start = Pose(x=1.0177643, y=3.2655622, heading=-0.0490708)  # a random start (seed 0, #14)
    assert run_episode(sim, start, safety_filter=SafetyFilter(doorway_model)).outcome == "goal"


def test_cli_prints_the_report_as_json(tmp_path, capsys):
    path = tmp_path / "model.json"
    constant_model(10.0).save(path)
    assert (
        main(
            ["evaluate", str(path), "--world", "paper", "--episodes", "2", "--seed", "3", "--json"]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["world"] == "paper" and report["episodes"] == 2 and report["seed"] == 3
    assert set(report["filtered"]) >= {
        "collision_rate",
        "goal_rate",
        "time_to_goal_mean",
        "min_clearance",
        "mean_intervention",
        "latency_median_us",
        "latency_p99_us",
    }


def test_cli_reports_the_assists_top_speed_and_braking_none_lifts_it(tmp_path, capsys):
    path = tmp_path / "model.json"
    constant_model(10.0).save(path)
    args = ["evaluate", str(path), "--world", "paper", "--episodes", "1", "--json"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["top_speed"] == pytest.approx(math.sqrt(0.9))
    assert main([*args, "--braking", "none"]) == 0
    assert json.loads(capsys.readouterr().out)["top_speed"] is None
    with pytest.raises(SystemExit) as usage:  # refused while parsing, before any work
        main([*args, "--braking", "-1"])
    assert usage.value.code == 2 and "argument --braking" in capsys.readouterr().err


def test_the_report_says_whether_the_assists_step_ran_compiled(tmp_path, capsys):
    """Its latency figures depend on it (casl.filter.compiled): the JSON and the table say so."""
    path = tmp_path / "model.json"
    constant_model(10.0).save(path)
    args = ["evaluate", str(path), "--world", "paper", "--episodes", "1"]
    compiled = "compiled" in available_backends()  # not with CASL_PUREPYTHON=1
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["compiled"] is compiled
    assert main(args) == 0
    said = "its step compiled" if compiled else "its step in Python"
    assert said in capsys.readouterr().out.splitlines()[0]


def test_cli_refuses_a_model_of_the_wrong_dynamics(tmp_path, capsys):
    path = tmp_path / "model.json"
    SafetyModel(sigma=1.0, centers=[[0.0, 0.0]], theta=[0.0], bias=1.0).save(path)
    assert main(["evaluate", str(path), "--world", "paper", "--episodes", "1"]) == 2
    assert "single_integrator" in capsys.readouterr().err


def test_the_repeat_driver_aims_at_each_crash_and_the_assist_stops_the_repeat(paper_model):
    report = evaluate(paper_model, World.load("paper"), episodes=4, seed=0, repeat_episodes=6)
    assert report.repeat is not None and report.repeat.episodes == 6
    assert len(report.shown_contacts) == len(paper_model.info["evidence"]["failures"]) > 0
    assert report.repeat.unfiltered.repeat_collision_rate >= 0.5  # driving at a crash repeats it
    assert report.repeat.filtered.repeat_collision_rate == 0.0
    assert report.repeat.filtered.collision_rate == 0.0
    assert report.filtered.repeat_collision_rate == 0.0
    assert "repeat driver" in report.format()


def test_shared_control_figures_are_reported_for_the_assisted_runs(paper_model):
    report = evaluate(paper_model, World.load("paper"), episodes=4, seed=0, repeat_episodes=0)
    f = report.filtered
    assert 0 < f.corrected_share < 1 and 0.5 < f.agreement <= 1
    assert f.time_to_goal_ratio is None or f.time_to_goal_ratio >= 0.9
    assert report.unfiltered.corrected_share == 0.0 and report.unfiltered.agreement == 1.0


def test_the_evaluation_uses_the_apps_assist_unless_told_otherwise(paper_model):
    from casl.filter import FilterConfig

    report = evaluate(paper_model, World.load("paper"), episodes=1, seed=0, repeat_episodes=0)
    defaults = FilterConfig()
    assert (report.alpha, report.level, report.weights) == (
        defaults.alpha,
        defaults.level,
        (1.0, defaults.turn_weight),
    )
    custom = evaluate(
        paper_model,
        World.load("paper"),
        episodes=1,
        seed=0,
        repeat_episodes=0,
        filter_config=FilterConfig(level=0.1),
    )
    assert custom.level == 0.1


def test_a_negative_seed_is_refused():
    with pytest.raises(InvalidConfig, match="seed"):
        evaluate(constant_model(1.0), World.load("paper"), episodes=1, seed=-1)


def test_cli_refuses_a_model_of_another_chair(tmp_path, capsys):
    from casl.core.barrier import BarrierPoints
    from casl.core.dynamics import Unicycle

    bigger = Unicycle(radius=0.45)
    path = tmp_path / "model.json"
    SafetyModel(
        sigma=0.3,
        centers=[[0.0, 0.0]],
        theta=[0.0],
        bias=1.0,
        dynamics="unicycle",
        dynamics_params=bigger.params(),
        barrier=BarrierPoints.footprint(bigger),
    ).save(path)
    assert main(["evaluate", str(path), "--world", "paper", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "footprint of radius 0.45 m" in err and err.count("\n") == 1


def test_failures_in_a_dataset_are_the_evidence_the_fit_stored():
    world = World.load("paper")
    dataset = scripted_dataset(world, n_runs=12, seed=0)
    model = fit(dataset).model
    from_dataset, from_model = failures_in(dataset, model), failures_of(model)
    assert len(from_dataset) == len(dataset.failures) == len(from_model) > 0
    for a, b in zip(from_dataset, from_model, strict=True):
        assert a.start == pytest.approx(b.start)
        assert a.contact == pytest.approx(b.contact)


def test_evaluate_repeats_the_failures_of_a_dataset_given_on_the_command_line(
    tmp_path, capsys, paper_model
):
    world = World.load("paper")
    dataset = scripted_dataset(world, n_runs=12, seed=1)
    (tmp_path / "runs.json").write_text(dataset.model_dump_json())
    paper_model.save(tmp_path / "model.json")
    argv = ["evaluate", str(tmp_path / "model.json"), "--world", "paper", "--episodes", "1"]
    assert main([*argv, "--dataset", str(tmp_path / "runs.json"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    expected = [f.contact for f in failures_in(dataset, paper_model)]
    np.testing.assert_allclose(report["shown_contacts"], expected)
    assert len(expected) == len(dataset.failures) > 0
