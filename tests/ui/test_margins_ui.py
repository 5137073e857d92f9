"""One profile across worlds (issue 25): a profile with runs in paper and doorway opens cluttered,
which it never drove. The floor shows h from the first moment and says whose runs it comes from,
and with the assist on, a drive straight ahead among cluttered's obstacles keeps moving and never
collides."""

from __future__ import annotations

import re

import numpy as np
import pytest
from playwright.sync_api import Page
from uihelpers import choose, expect_text, field, hold, open_profile, session_of, unique, wait_for

import casl
from app.server import CaslApp
from casl.simulation.drivers import person_dataset

pytestmark = pytest.mark.ui


def test_a_world_never_driven_has_h_and_an_assist_from_the_profiles_margins(
    page: Page, casl_app: CaslApp
):
    name = unique("Margins")
    open_profile(page, name)
    expect_text(page, re.compile(r"Runs: 0 "))
    session = session_of(casl_app, name)
    for world in ("paper", "doorway"):
        runs = person_dataset(casl.World.load(world), 0.3, n_runs=8, seed=1)
        session.hub.store.import_dataset(runs, source="test: a person with a 0.3 m margin")
    choose(page, "World", "cluttered")
    expect_text(page, re.compile(r"Runs: 0 "))  # nothing driven here
    wait_for(
        lambda: session.hub.view("cluttered").product is not None,
        timeout=90,
        what="h on cluttered's floor from the runs in paper and doorway",
    )
    expect_text(page, re.compile(r"h from your runs in doorway and paper"), timeout=30_000)
    product = session.hub.view("cluttered").product
    assert product.drawing.zero.size > 0  # h = 0 is drawn round cluttered's obstacles

    field(page, "Safety assist").check()
    expect_text(page, re.compile(r"Safety assist: on"))
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    start = sim.state.copy()
    hold(page, "Forward", lambda: sim.done or sim.t >= 25.0, timeout=120, what="25 s of Forward")
    assert sim.outcome != "collision" and sim.min_clearance >= 0.0
    assert np.hypot(*(sim.state[:2] - start[:2])) >= 1.5  # the assist let the chair drive on
    if not sim.done:
        page.get_by_role("button", name="Stop run").click()
    expect_text(page, re.compile(r"Run 1 stored"))


def test_a_cautious_profile_is_let_slowly_through_a_door_narrower_than_its_margin(
    page: Page, casl_app: CaslApp
):
    """A person who keeps 0.5 m from everything, with runs in paper only, opens doorway: its
    door leaves 0.15 m a side, under their comfortable margin but over their ``h = 0`` (passes
    that close succeeded). With the assist on, Forward from start 2, straight at the door, is
    let on through it slowly (``casl.FilterConfig.creep_speed``), the readout says so, and the
    chair reaches the goal without touching the frame."""
    name = unique("Cautious")
    open_profile(page, name)
    session = session_of(casl_app, name)
    runs = person_dataset(casl.World.load("paper"), 0.5, n_runs=8, seed=0)
    session.hub.store.import_dataset(runs, source="test: a person with a 0.5 m margin")
    choose(page, "World", "doorway")
    expect_text(page, re.compile(r"h from your runs in paper"), timeout=90_000)
    field(page, "Safety assist").check()
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    assert session.state.assist_info().creep_speed == casl.FilterConfig().creep_speed
    choose(page, "Start pose", "2")
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    seen: list[str] = []

    def done_reading() -> bool:
        text = page.locator("p", has_text=re.compile(r"^Safety assist:")).first.inner_text()
        seen.append(text)
        return sim.done

    hold(page, "Forward", done_reading, timeout=150, what="the run to end with Forward held")
    assert sim.outcome == "goal" and sim.min_clearance > 0.0
    creeping = [t for t in seen if "closer than you like to be" in t]
    assert creeping, "the readout never said the chair was let on slowly"
    assert re.search(
        r"it lets the chair on slowly, at most 0\.30 m/s toward what is near", creeping[0]
    )
    assert not any("to get out" in t for t in seen)  # never taken for held at the door
