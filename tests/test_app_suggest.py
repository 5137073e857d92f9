"""The app's side of the suggestions: the fit process draws the uncertainty and suggests for the
world the job names; a tab starts from a suggested pose; a compare answer enters the ranking
(ties allowed) and keeps the comfort threshold."""

from __future__ import annotations

import numpy as np
import pytest

from app.fitting import UNCERTAINTY_RESOLUTION, FitService, compute
from app.profiles import ProfileHub
from app.tabstate import Mode, TabState
from casl.core.errors import InvalidConfig
from casl.data.demonstrations import Dataset
from casl.data.world import Pose, World
from casl.learner import fit_config_for
from casl.simulation.drivers import scripted_dataset
from casl.storage import Store


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("paper")


@pytest.fixture(scope="module")
def examples(world) -> Dataset:
    return scripted_dataset(world, n_runs=6, seed=1)  # it names its world, as the hub's jobs do


def test_the_fit_process_draws_the_uncertainty_and_suggests_for_the_named_world(examples, world):
    product = compute(examples, fit_config_for(examples, world).config, world.bounds)
    image = product.drawing.uncertainty
    width, depth = world.size
    assert image is not None and image.shape == (
        round(depth / UNCERTAINTY_RESOLUTION),
        round(width / UNCERTAINTY_RESOLUTION),
        4,
    )
    assert (
        image[..., 3].max() > 150 and image[..., 3].min() < 20
    )  # unsure somewhere, sure elsewhere
    kinds = [s.kind for s in product.suggestions]
    assert kinds[:3] == ["drive"] * 3 and set(kinds) <= {"drive", "compare"}
    unnamed = Dataset.model_validate(examples.model_dump(exclude={"world"}))
    assert compute(unnamed, fit_config_for(unnamed, world).config, world.bounds).suggestions == ()


def test_a_tab_starts_its_runs_from_a_suggested_pose_until_another_start_is_chosen(world):
    state = TabState()
    state.change_world(world)
    here = Pose(x=2.0, y=5.0, heading=-1.0)
    assert state.start_here(here)
    assert state.start_pose() == (2.0, 5.0, -1.0)
    assert state.start_run() is None and state.mode is Mode.RECORDING
    np.testing.assert_allclose(state.sim.state, [2.0, 5.0, -1.0])
    state.discard_run()
    state.set_start(1)
    first = world.starts[1]
    assert state.start_pose() == (first.x, first.y, first.heading)


@pytest.fixture
def hub(tmp_path, world):
    store = Store(tmp_path / "casl.db")
    store.create_profile("bob")
    service = FitService(debounce=0.05, processes=False)
    yield ProfileHub(store.open_profile("bob"), service)
    service.close()
    store.close()


def test_a_compare_answer_orders_runs_within_their_rating_and_keeps_the_threshold(hub, world):
    hub.load_examples(world, scripted_dataset(world, n_runs=6, seed=2))
    ok = [r.id for r in hub.view("paper").runs if not r.failed]
    a, b, c = ok[:3]
    hub.rate(world, a, 2)
    hub.rate(world, b, 4)
    hub.rate(world, c, 4)
    hub.set_comfortable_from(world, 3)  # a is too close
    hub.compare(world, c, b, "A")  # c felt safer than b, both rated 4
    ranking = hub.store.ranking()
    assert ranking.kind == "ratings" and ranking.ratings == {a: 2, b: 4, c: 4}
    assert ranking.order == ((a,), (b,), (c,)) and ranking.comfortable_from == 3
    assert hub.store.ranking_history()[-1].entries["order"] == [[a], [b], [c]]
    labels = {r.id: (r.label, r.reward) for r in hub.view("paper").runs}
    assert labels[a] == ("semisafe", pytest.approx(0.45))
    assert labels[b] == ("safe", pytest.approx(1.15 - 0.0875))  # within a quarter step of a 4
    assert labels[c] == ("safe", pytest.approx(1.15 + 0.0875))
    hub.compare(world, b, c, "about the same")
    assert hub.store.ranking().order == ((a,), (b, c))
    with pytest.raises(InvalidConfig, match="rated 2 and 4"):
        hub.compare(world, a, b, "A")  # the ratings say it already
    with pytest.raises(InvalidConfig, match="rate run"):
        hub.compare(world, a, ok[3], "B")
    assert hub.fits.wait_idle(60)


def test_a_new_rating_keeps_the_answers_order_and_lands_at_its_ratings_own_reward(hub, world):
    hub.load_examples(world, scripted_dataset(world, n_runs=10, seed=2))
    r1, r2, r3, r4, r5, r6 = [r.id for r in hub.view("paper").runs if not r.failed][:6]
    for run, rating in ((r1, 1), (r2, 2), (r3, 3), (r4, 4), (r5, 5), (r6, 3)):
        hub.rate(world, run, rating)
    hub.compare(world, r6, r3, "A")

    def groups():
        return [set(g) for g in hub.store.ranking().order]

    assert groups() == [{r1}, {r2}, {r3}, {r6}, {r4}, {r5}]
    hub.rate(world, r1, 3)  # between r3 and r6: nothing said it is safer or less safe than them
    assert groups() == [{r2}, {r3}, {r1}, {r6}, {r4}, {r5}]
    reward = {r.id: r.reward for r in hub.view("paper").runs}
    assert reward[r1] == pytest.approx(0.8) and reward[r3] < reward[r1] < reward[r6]
    hub.rate(world, r5, 3)  # joins the middle group, r1's
    assert groups() == [{r2}, {r3}, {r1, r5}, {r6}, {r4}]
    assert hub.store.ranking().comfortable_from == 3  # the default threshold, kept
    assert hub.fits.wait_idle(60)
