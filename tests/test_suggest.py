"""casl.suggest: reachable drive suggestions, compare and rate questions, determinism, speed and
bad input."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

import casl
from casl.active.suggest import ANSWERS, QUESTION, check_world
from casl.simulation.drivers import plan_route

RADIUS = casl.WheelchairConfig().radius


@pytest.fixture(scope="module", params=["paper", "doorway"])
def case(request):
    world = casl.World.load(request.param)
    data = casl.scripted_dataset(world, n_runs=8, seed=1)
    return world, data, casl.fit(data, casl.fit_config_for(data, world).config)


def drives(found):
    return [s for s in found if s.kind == "drive"]


def test_drive_starts_are_free_on_the_floor_away_from_the_goal_facing_a_reachable_target(case):
    world, data, result = case
    found = casl.suggest(data, world, k=3, result=result, kinds=["drive"])
    assert len(found) == 3
    xmin, xmax, ymin, ymax = world.bounds
    for s in found:
        assert s.start is not None and s.target is not None and s.reason and 0 <= s.score <= 1
        start, target = np.array([s.start.x, s.start.y]), np.array(s.target.center)
        assert world.obstacle_distance([start], RADIUS)[0] > 0  # the footprint is free ...
        assert xmin + RADIUS < start[0] < xmax - RADIUS and ymin + RADIUS < start[1] < ymax - RADIUS
        assert world.obstacle_distance([target], RADIUS)[0] > 0
        assert math.dist(start, world.goal.center) > world.goal.radius + 1.0  # not ended at once
        bearing = math.atan2(*(target - start)[::-1])
        assert abs(math.remainder(bearing - s.start.heading, 2 * math.pi)) < 1e-3
        route = plan_route(world, start, target, margin=0.0, radius=RADIUS)  # raises if none
        assert np.hypot(*(route[-1] - target)) < 0.1
    centres = np.array([s.target.center for s in found])
    assert min(math.dist(a, b) for i, a in enumerate(centres) for b in centres[i + 1 :]) >= 1.5


def test_drive_targets_are_fresh_floor_or_floor_that_rests_on_few_runs(case):
    """Floor that many runs agree on teaches nothing more: no target where more than two runs
    went, even where h is near 0 or a failure's blame is undecided."""
    world, data, result = case
    counted = casl.uncertainty_of(result, data, measure="coverage")
    for s in casl.suggest(data, world, k=3, result=result, kinds=["drive"]):
        assert s.target is not None
        runs = counted.covering([s.target.center])[0]
        assert runs <= 2, s.reason
        assert ("No run has been here yet" in s.reason) == (runs == 0)


def test_drive_starts_lie_2_5_to_4_m_from_the_target_on_fresh_floor_with_room_to_set_off(case):
    """The way to the target teaches too (the map is wrong wherever nobody has driven): each
    start is on floor no run came within sigma of, with 0.3 m round the footprint, where the
    worlds have such floor in reach."""
    world, data, result = case
    counted = casl.uncertainty_of(result, data, measure="coverage")
    found = casl.suggest(data, world, k=3, result=result, kinds=["drive"])
    assert found
    for s in found:
        assert s.start is not None and s.target is not None
        start = [s.start.x, s.start.y]
        assert 2.5 - 0.1 <= math.dist(start, s.target.center) <= 4.0 + 0.1  # the start grid's cell
        assert counted.covering([start])[0] == 0, s.reason
        assert world.obstacle_distance([start], RADIUS)[0] >= 0.3


def test_the_same_seed_gives_the_same_suggestions(case):
    world, data, result = case
    a = casl.suggest(data, world, k=3, seed=4, result=result)
    b = casl.suggest(data, world, k=3, seed=4)  # fitted inside, with the same settings
    assert a == b


def test_k_bounds_the_list_which_always_holds_a_drive(case):
    world, data, result = case
    for k in (1, 2, 5):
        found = casl.suggest(data, world, k=k, result=result)
        assert 1 <= len(found) <= k and drives(found)
        assert [s.score for s in found[:-1]] == sorted((s.score for s in found[:-1]), reverse=True)


def test_compare_asks_about_two_runs_of_close_rewards_that_share_floor_once(case):
    world, data, result = case
    asked = casl.suggest(data, world, k=50, result=result, kinds=["compare"])
    assert asked
    rewards = {d.id: d.reward for d in data.demonstrations}
    span = np.ptp([d.reward for d in data.successes])
    for s in asked:
        a, b = s.runs
        assert s.question == QUESTION and s.answers == ANSWERS and a != b
        assert not data.demonstrations[[d.id for d in data.demonstrations].index(a)].is_failure
        assert s.score <= math.exp(-abs(rewards[a] - rewards[b]) / (0.15 * span)) + 1e-6
        assert abs(rewards[a] - rewards[b]) <= 0.15 * span  # never two runs the ratings part
    best = asked[0].runs
    again = casl.suggest(data, world, k=50, result=result, kinds=["compare"], answered=[best])
    assert best not in [s.runs for s in again] and len(again) == len(asked) - 1


def test_rate_proposes_only_the_runs_not_rated(case):
    world, data, result = case
    unrated = data.successes[0].id
    ranked = data.with_demonstrations(
        [
            d if d.id == unrated or d.is_failure else d.model_copy(update={"rank": i})
            for i, d in enumerate(data.demonstrations)
        ]
    )
    found = casl.suggest(ranked, world, k=20, result=result, kinds=["rate"])
    assert [s.runs for s in found] == [(unrated,)]
    assert unrated in found[0].reason and "not rated" in found[0].reason


def test_a_suggestion_after_a_refit_reuses_that_fit(monkeypatch):
    """What keeps a suggestion within the issue's 0.5 s of a refit (timed, 0.05 s median, in
    bench/active_learning.py): given the fit, nothing is fitted again."""
    world = casl.World.load("paper")
    data = casl.scripted_dataset(world, n_runs=20, seed=0)
    result = casl.fit(data, casl.fit_config_for(data, world).config)

    def no_refit(*args, **kwargs):
        raise AssertionError("suggest fitted again")

    for module in ("casl.active.suggest", "casl.active.uncertainty"):
        monkeypatch.setattr(importlib.import_module(module), "fit", no_refit)
    found = casl.suggest(data, world, k=3, seed=0, result=result)
    assert any(s.kind == "drive" for s in found)


@pytest.mark.parametrize(
    "styles, n_runs, why",
    [
        ((), 0, "no runs yet"),
        (("careful",), 1, "No run has been here yet"),
        (("crashing",), 2, "The map is unsure here"),
    ],
)
def test_few_or_only_failed_runs_still_give_drive_suggestions_that_say_why(styles, n_runs, why):
    world = casl.World.load("paper")
    data = casl.scripted_dataset(world, n_runs=n_runs, seed=0, styles=styles or ("careful",))
    found = casl.suggest(data, world, k=3)
    assert drives(found) and all(s.reason for s in found)
    assert why in drives(found)[0].reason
    for s in drives(found):
        assert world.obstacle_distance([[s.start.x, s.start.y]], RADIUS)[0] > 0
        assert f"Start at ({s.start.x:.1f}, {s.start.y:.1f})" in s.reason  # says where to go


def test_compare_or_rate_alone_without_runs_says_why_it_cannot():
    world = casl.World.load("paper")
    empty = casl.scripted_dataset(world, n_runs=0, seed=0)
    with pytest.raises(casl.NoSuggestion, match="no runs yet"):
        casl.suggest(empty, world, kinds=["compare", "rate"])


def test_a_world_the_runs_were_not_driven_in_is_refused(case):
    world, data, _ = case
    other = casl.World.load("doorway" if world.name == "paper" else "paper")
    with pytest.raises(casl.WorldMismatch, match=f"driven in world '{world.name}'"):
        casl.suggest(data, other)
    unnamed = casl.Dataset.model_validate(data.model_dump(exclude={"world"}))
    shifted = unnamed.with_demonstrations(
        [
            d.model_copy(update={"states": d.states + np.array([9.0, 0.0, 0.0])})
            for d in unnamed.demonstrations
        ]
    )
    with pytest.raises(casl.WorldMismatch, match="off the floor"):
        check_world(shifted, world)
    with pytest.raises(casl.WorldMismatch, match="single_integrator"):
        casl.suggest(casl.paper_dataset(seed=0), world)
