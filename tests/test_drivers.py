import numpy as np
import pytest

from casl.core.errors import InvalidConfig
from casl.data.demonstrations import Dataset
from casl.data.world import World, list_worlds
from casl.simulation.drivers import STYLES, plan_route, scripted_dataset, scripted_runs


@pytest.fixture(scope="module", params=list_worlds())
def world_runs(request):
    world = World.load(request.param)
    return world, scripted_runs(world, n_runs=8, seed=3)


def test_same_seed_gives_the_same_runs_and_another_seed_other_runs():
    world = World.load("paper")
    a = scripted_runs(world, n_runs=4, seed=7)
    b = scripted_runs(world, n_runs=4, seed=7)
    c = scripted_runs(world, n_runs=4, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.states, y.states)
        np.testing.assert_array_equal(x.controls, y.controls)
    assert not all(np.array_equal(x.states, z.states) for x, z in zip(a, c, strict=True))


def test_crashing_drivers_really_collide_and_stop_at_contact(world_runs):
    world, runs = world_runs
    crashes = [r for r in runs if r.metadata["style"] == "crashing"]
    assert crashes
    for run in crashes:
        assert run.outcome == "collision" and run.label == "failure" and run.reward == -0.5
        last = world.obstacle_distance(run.states[-1:, :2], 0.35)[0]
        assert 0.0 <= last <= 1e-9
        assert np.all(world.obstacle_distance(run.states[:, :2], 0.35) >= 0.0)


def test_successful_runs_reach_the_goal_with_the_clearance_reward(world_runs):
    world, runs = world_runs
    for run in runs:
        if run.outcome == "goal":
            clearance = world.obstacle_distance(run.states[:, :2], 0.35).min()
            assert run.metadata["min_clearance"] == pytest.approx(clearance, abs=1e-9)
            assert run.reward == pytest.approx(5.0 * clearance)
            assert run.label == ("semisafe" if clearance < 0.05 else "safe")
            assert world.in_goal(run.states[-1:, :2])[0]
    careful = [r for r in runs if r.metadata["style"] == "careful"]
    assert all(r.outcome == "goal" for r in careful)


def test_careful_drivers_keep_further_away_than_daring_ones():
    world = World.load("paper")
    runs = scripted_runs(world, n_runs=16, seed=0, styles=("careful", "daring"))
    clearance = {
        s: np.mean([r.metadata["min_clearance"] for r in runs if r.metadata["style"] == s])
        for s in ("careful", "daring")
    }
    assert clearance["careful"] > clearance["daring"] + 0.1


def test_routes_keep_their_margin_where_the_room_allows():
    world = World.load("paper")
    route = plan_route(world, (0.8, 0.8), world.goal.center, margin=0.6)
    away_from_walls = world.clearance(route, floor=False) - 0.35
    assert away_from_walls.min() > 0.5
    assert (
        np.hypot(*(route[0] - (0.8, 0.8))) < 1e-9
        and np.hypot(*(route[-1] - world.goal.center)) < 1e-9
    )


def test_scripted_dataset_is_a_valid_unicycle_dataset_with_every_label():
    world = World.load("doorway")
    dataset = scripted_dataset(world, n_runs=8, seed=0)
    assert dataset.dynamics == "unicycle" and dataset.dynamics_params["lookahead"] == 0.3
    assert {d.metadata["style"] for d in dataset.demonstrations} == set(STYLES)
    assert dataset.failures and dataset.successes
    again = Dataset.from_json_dict(dataset.to_json_dict())
    assert [d.id for d in again.demonstrations] == [d.id for d in dataset.demonstrations]


def test_unknown_style_is_refused():
    with pytest.raises(InvalidConfig, match="reckless"):
        scripted_runs(World.load("paper"), n_runs=1, seed=0, styles=("reckless",))


def test_the_same_scripted_runs_again_come_from_memory_as_independent_copies():
    """Load example runs, the tests and the benchmarks ask for the same runs many times."""
    from casl.simulation.drivers import _remembered_run

    world = World.load("doorway")
    first = scripted_dataset(world, n_runs=3, seed=5)
    hits = _remembered_run.cache_info().hits
    again = scripted_dataset(world, n_runs=4, seed=5)  # the first three remembered, one new
    assert _remembered_run.cache_info().hits == hits + 3

    def as_json(runs):
        return [d.model_dump_json() for d in runs]

    assert as_json(again.demonstrations[:3]) == as_json(first.demonstrations)
    again.demonstrations[0].states[0, 0] += 1.0  # a copy: what is remembered stays as it was
    assert as_json(scripted_dataset(world, n_runs=3, seed=5).demonstrations) == as_json(
        first.demonstrations
    )
