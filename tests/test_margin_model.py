"""The margins model (casl.core.margin_model, casl.learner.margins): h over the clearance at the
rim, learned from runs in several worlds, drawn on any world's floor, filed as casl.model/v3."""

from __future__ import annotations

import json

import numpy as np
import pytest

import casl
from casl.core.errors import InvalidConfig, InvalidDemonstration, InvalidModel
from casl.core.margin_model import MarginModel, clearance_and_gradient, load_model, on_floor
from casl.learner.margins import build_margin_program, combine
from casl.simulation.drivers import person_dataset, rated_by_margin


@pytest.fixture(scope="module")
def paper() -> casl.World:
    return casl.World.load("paper")


@pytest.fixture(scope="module")
def doorway() -> casl.World:
    return casl.World.load("doorway")


@pytest.fixture(scope="module")
def paper_runs(paper: casl.World) -> casl.Dataset:
    return casl.scripted_dataset(paper, n_runs=8, seed=0)


@pytest.fixture(scope="module")
def doorway_runs(doorway: casl.World) -> casl.Dataset:
    return casl.scripted_dataset(doorway, n_runs=8, seed=1)


def margins(dataset: casl.Dataset, **extra: object) -> casl.FitConfig:
    return casl.fit_config_for(dataset, overrides={"space": "margins", **extra}).config


@pytest.fixture(scope="module")
def fitted(paper_runs: casl.Dataset, doorway_runs: casl.Dataset) -> casl.FitResult:
    return casl.fit([paper_runs, doorway_runs], margins(paper_runs))


def test_clearance_gradient_matches_the_distance_to_a_round_obstacle(paper: casl.World) -> None:
    points = np.array([[4.0, 1.5], [5.5, 3.2], [2.5, 4.0]])  # around the disc at (4, 3.2), r 0.8
    d, g = clearance_and_gradient(paper, points)
    away = points - (4.0, 3.2)
    np.testing.assert_allclose(d, np.hypot(*away.T) - 0.8, atol=1e-12)
    np.testing.assert_allclose(g, away / np.hypot(*away.T)[:, None], atol=1e-6)


def test_a_fit_across_two_worlds_names_both_and_blames_every_contact(
    fitted: casl.FitResult,
) -> None:
    model = fitted.model
    assert isinstance(model, MarginModel)
    assert fitted.status == "optimal"
    assert model.worlds == ("doorway", "paper")
    assert model.describe_origin() == "from your runs in doorway and paper"
    assert fitted.credit.contacts_blamed.all() and fitted.contacts_missed == ()
    assert set(fitted.credit.worlds) == {"doorway", "paper"}


def test_h_never_falls_with_more_room(fitted: casl.FitResult) -> None:
    """Monotone where the program checks it (8 times a width), and between by at most 1e-3."""
    model = fitted.model
    assert isinstance(model, MarginModel)
    h = model.h_margin(np.linspace(model.low, model.cap + 1.0, 4000))
    assert np.all(h >= np.maximum.accumulate(h) - 1e-3)
    assert h[-1] - h[0] > 1.0
    assert model.h_margin(model.cap + 5.0)[0] == pytest.approx(model.h_margin(model.cap)[0])


def test_credit_blames_what_no_successful_run_came_as_close_to(
    fitted: casl.FitResult, paper_runs: casl.Dataset, doorway_runs: casl.Dataset
) -> None:
    """A failed run's approach at clearances successful runs kept is exonerated; its end,
    closer than any of them came, is blamed."""
    credit = fitted.credit
    assert credit.blamed.any() and credit.exonerated.any()
    for run_id in credit.demonstration_ids:
        assert credit.blamed[credit.of(run_id)][-1], run_id
    combined = combine([paper_runs, doorway_runs])
    worlds = {"paper": casl.World.load("paper"), "doorway": casl.World.load("doorway")}
    model = fitted.model
    assert isinstance(model, MarginModel)
    closest_safe = min(
        float(worlds[d.model_extra["world"]].clearance(d.states[:, :2]).min()) - 0.35
        for d in combined.successes
    )
    for i, run_id in enumerate(credit.demonstration_ids):
        world = worlds[credit.worlds[i]]
        mask = credit.of(run_id)
        far = world.clearance(credit.points[mask]) > closest_safe + 0.2
        assert not credit.blamed[mask][far].any(), run_id


def test_ratings_set_the_margin_a_cautious_person_is_kept_farther(paper: casl.World) -> None:
    levels = []
    for margin in (0.15, 0.5):
        result = casl.fit(person_dataset(paper, margin, n_runs=8), margins(paper_dataset_stub()))
        model = result.model
        assert isinstance(model, MarginModel)
        levels.append(model.clearance_at(casl.FilterConfig().level))
    assert levels[0] is not None and levels[1] is not None
    assert levels[1] > levels[0] + 0.2


def paper_dataset_stub() -> casl.Dataset:
    """Any unicycle dataset: the settings rule reads only its dynamics."""
    return casl.Dataset.model_validate({"dynamics": "unicycle", "dt": 0.05})


def test_a_run_rated_too_close_bounds_h_where_it_came_closest(
    paper: casl.World, paper_runs: casl.Dataset
) -> None:
    rated = rated_by_margin(paper_runs, paper, 0.3)
    with_bound = build_margin_program(rated, margins(rated))
    without = build_margin_program(rated, margins(rated, margin_too_close=False))
    semisafe = sum(d.label == "semisafe" for d in rated.demonstrations)
    assert semisafe > 0
    assert len(with_bound.closest) == semisafe and len(without.closest) == 0
    assert with_bound.n_xi == without.n_xi + semisafe


def test_the_floor_drawing_keeps_the_level_sets_within_two_centimetres(
    fitted: casl.FitResult, doorway: casl.World
) -> None:
    model = fitted.model
    assert isinstance(model, MarginModel)
    floor = model.for_world(doorway)
    assert isinstance(floor, casl.SafetyModel)
    assert floor.info["margins"]["world"] == "doorway"
    points = np.random.default_rng(0).uniform((0, 0), (8, 6), (20000, 2))
    clearance = doorway.clearance(points)
    for level in (0.0, casl.FilterConfig().level):
        at = model.clearance_at(level)
        assert at is not None
        wrong = (floor.h(points) >= level) != (model.h(doorway, points) >= level)
        assert np.all(np.abs(clearance[wrong] - at) <= 0.02)
    assert model.for_world(doorway) is floor  # drawn once per world


def test_the_assist_reads_a_margins_model_in_the_world_it_is_given(
    fitted: casl.FitResult,
) -> None:
    cluttered = casl.World.load("cluttered")  # never driven
    assist = casl.SafetyFilter(fitted.model, world=cluttered)
    assert assist.compiled == casl.SafetyFilter(fitted.floor_model(cluttered)).compiled
    start = cluttered.starts[0].as_array()
    floor = fitted.floor_model(cluttered)
    same = casl.SafetyFilter(floor).filter(start, [0.5, 0.0])
    result = assist.filter(start, [0.5, 0.0])
    np.testing.assert_array_equal(result.u, same.u)
    assert result.h == same.h
    np.testing.assert_allclose(
        floor.h_states(start[None]), fitted.model.h_states(cluttered, start[None]), atol=0.1
    )
    with pytest.raises(InvalidConfig, match="world"):
        casl.SafetyFilter(fitted.model)


def test_the_v3_file_round_trips_and_older_files_still_load(
    fitted: casl.FitResult, paper_runs: casl.Dataset, tmp_path, paper: casl.World
) -> None:
    path = tmp_path / "m.json"
    fitted.model.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "casl.model/v3" and doc["features"]["kind"] == "clearance"
    loaded = load_model(path)
    assert isinstance(loaded, MarginModel)
    s = np.linspace(-0.1, 2.0, 50)
    np.testing.assert_allclose(loaded.h_margin(s), fitted.model.h_margin(s))  # type: ignore[union-attr]
    floor = casl.fit(paper_runs)  # the positional model, casl.model/v2
    floor.model.save(tmp_path / "v2.json")
    assert isinstance(casl.load_model(tmp_path / "v2.json"), casl.SafetyModel)
    assert on_floor(floor.model, None) is floor.model
    with pytest.raises(InvalidModel, match=r"casl\.load_model"):
        casl.SafetyModel.from_json_dict(doc)
    doc["features"]["cap"] = doc["features"]["low"] - 1
    with pytest.raises(InvalidModel, match="low must be below cap"):
        MarginModel.from_json_dict(doc)


def test_a_person_who_found_every_run_too_close_is_not_held_in_open_floor(doorway: casl.World):
    """Every doorway run passes the door closer than 0.5 m: all rated too close, so h stays
    below the assist's level everywhere; the level then comes down to what h reaches."""
    runs = person_dataset(doorway, 0.5, n_runs=8)
    assert all(d.label != "safe" for d in runs.demonstrations)
    model = casl.fit(runs, margins(runs)).model
    assert isinstance(model, MarginModel)
    paper = casl.World.load("paper")
    assist = casl.SafetyFilter(model, world=paper)
    highest = float(model.h_margin(model.cap)[0])
    assert highest < casl.FilterConfig().level and assist.level == pytest.approx(0.5 * highest)
    open_floor = np.array([4.0, 6.0, 0.0])  # 1.6 m from the obstacle, 2 m from the walls
    result = assist.filter(open_floor, [0.5, 0.0])
    assert result.u[0] == pytest.approx(0.5) and not result.active


def test_a_margins_model_pickles_with_its_floors(fitted: casl.FitResult, doorway: casl.World):
    """The app's fit runs in a solver process: its result crosses back pickled."""
    import pickle

    model = fitted.model
    assert isinstance(model, MarginModel)
    floor = model.for_world(doorway)
    back = pickle.loads(pickle.dumps(fitted))
    np.testing.assert_array_equal(back.model.for_world(doorway).theta, floor.theta)
    np.testing.assert_array_equal(back.model.h_margin([0.1, 0.5]), model.h_margin([0.1, 0.5]))


def test_runs_that_name_no_world_are_refused_by_name() -> None:
    demo = {
        "id": "r1",
        "label": "safe",
        "reward": 1.0,
        "states": [[1, 1, 0], [1.1, 1, 0]],
        "controls": [[0.5, 0], [0.5, 0]],
    }
    dataset = casl.Dataset.model_validate(
        {"dynamics": "unicycle", "dt": 0.1, "demonstrations": [demo]}
    )
    with pytest.raises(InvalidDemonstration, match=r"r1.*names no world"):
        casl.fit(dataset, margins(dataset))


def test_datasets_of_one_world_keep_their_ids_and_clashing_ids_get_the_world(
    paper_runs: casl.Dataset, doorway_runs: casl.Dataset
) -> None:
    both = combine([paper_runs, doorway_runs])
    ids = [d.id for d in both.demonstrations]
    assert len(set(ids)) == len(ids)
    assert all(i.split("/")[0] in ("paper", "doorway") for i in ids)  # every scripted id clashes
    assert {d.model_extra["world"] for d in both.demonstrations} == {"paper", "doorway"}


def test_margins_need_the_wheelchair(paper_runs: casl.Dataset) -> None:
    point = casl.paper_dataset(seed=0)
    with pytest.raises(InvalidConfig, match="unicycle"):
        casl.fit(point, casl.FitConfig(space="margins"))


def person_with_a_spot(margin: float = 0.3) -> tuple[casl.World, casl.Dataset, np.ndarray]:
    """A person's runs in paper who kept away from a spot at (6.2, 5.45) as from an obstacle
    (a wet patch), with the runs that crossed it failed there; paper's floor has nothing there.
    ``(paper, runs, the spot's contacts)``."""
    from casl.simulation.drivers import person_dataset

    paper = casl.World.load("paper")
    doc = paper.model_dump(mode="json")
    spot = {"kind": "circle", "center": [6.2, 5.45], "radius": 0.25}
    felt = casl.World.model_validate({**doc, "obstacles": [*doc["obstacles"], spot]})
    runs = person_dataset(felt, margin, n_runs=12)
    contacts = np.array([d.metadata["contact"] for d in runs.failures])
    at_spot = contacts[np.hypot(*(contacts - (6.2, 5.45)).T) < 0.3]
    assert len(at_spot) >= 1  # the data has the case
    return paper, runs, at_spot


def test_a_residual_is_learned_only_for_a_failure_the_margins_cannot_explain(
    paper: casl.World,
) -> None:
    """Crashes into walls and obstacles are the margins' to explain: no residual. A failure at a
    spot with nothing near is not: a residual on that world's floor, below 0 there."""
    from casl.simulation.drivers import person_dataset

    plain = person_dataset(paper, 0.3, n_runs=12)
    with_residual = margins(plain, margin_residual=True)
    assert casl.fit(plain, with_residual).model.residuals == {}
    world, runs, at_spot = person_with_a_spot()
    alone = casl.fit(runs, margins(runs)).model
    fitted = casl.fit(runs, margins(runs, margin_residual=True))
    assert set(fitted.model.residuals) == {"paper"}
    assert np.all(alone.h(world, at_spot) > 0.0)  # the margins see nothing there
    assert np.all(fitted.model.h(world, at_spot) < 0.0)  # the residual does
    assert bool(np.all(fitted.credit.contacts_blamed))
    # what carries to another world is the margins alone
    doorway = casl.World.load("doorway")
    xy = np.random.default_rng(0).uniform((0.5, 0.5), (7.5, 5.5), (200, 2))
    np.testing.assert_array_equal(fitted.model.h(doorway, xy), alone.h(doorway, xy))
    np.testing.assert_array_equal(fitted.model.without_residuals().h(world, xy), alone.h(world, xy))


def test_a_model_with_a_residual_keeps_it_through_its_file(tmp_path) -> None:
    world, runs, at_spot = person_with_a_spot()
    model = casl.fit(runs, margins(runs, margin_residual=True)).model
    model.save(tmp_path / "m.json")
    loaded = casl.load_model(tmp_path / "m.json")
    assert set(loaded.residuals) == {"paper"}
    xy = np.vstack([at_spot, np.random.default_rng(1).uniform(0.5, 7.5, (100, 2))])
    np.testing.assert_allclose(loaded.h(world, xy), model.h(world, xy), rtol=0, atol=1e-12)
    np.testing.assert_allclose(loaded.grad(world, xy), model.grad(world, xy), atol=1e-12)
    assert loaded.for_world(world).info["margins"]["residual"] is True
