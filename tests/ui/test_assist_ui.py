"""The assist's promise in the browser: after a crash, the same drive from the same start with
Safety assist on does not crash again, and the chair still moves: into the goal the runs reached,
and, asked for more, at the assist's top speed."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from playwright.sync_api import Page
from uihelpers import (
    choose,
    expect_text,
    field,
    hold,
    load_examples,
    open_profile,
    row,
    session_of,
    unique,
    wait_for,
    wait_for_world,
)

from app.server import CaslApp
from app.tabstate import NO_SAFE_RUN

pytestmark = pytest.mark.ui


def test_a_repeat_of_a_crash_with_the_assist_on_does_not_crash(page: Page, casl_app: CaslApp):
    name = unique("Repeat")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    # Start 1 of the paper world faces the round obstacle: straight ahead is a collision.
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    hold(
        page,
        "Forward",
        lambda: session.state.sim.outcome == "collision",
        timeout=60,
        what="the crash",
    )
    expect_text(page, re.compile(r"Run 13 stored: failure \(collision\)"))
    crash = session.hub.store.runs("paper")[-1]
    assert crash.failed and "contact" in crash.metadata
    expect_text(page, re.compile(r"Runs: 13 "))
    wait_for(
        lambda: (
            session.hub.view("paper").product is not None
            and not session.hub.view("paper").fitting
            and len(session.hub.view("paper").product.model.info["evidence"]["failures"]) == 4
        ),
        timeout=60,
        what="the refit that saw the crash",
    )
    field(page, "Safety assist").check()
    expect_text(page, re.compile(r"Safety assist: on"))
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    start = session.state.sim.state.copy()
    sim = session.state.sim
    crash_time = crash.n_samples * crash.dt
    # The same drive from the same start, for twice as long (simulated time) as the crash took.
    hold(
        page, "Forward", lambda: sim.done or sim.t >= 2 * crash_time, timeout=60, what="the repeat"
    )
    assert sim.outcome != "collision" and sim.min_clearance >= 0.0
    assert np.hypot(*(sim.state[:2] - start[:2])) >= 1.0  # the assist let the chair drive
    contact = np.asarray(crash.metadata["contact"])
    assert np.hypot(*(sim.state[:2] - contact)) > session.config.radius
    if not sim.done:
        page.get_by_role("button", name="Stop run").click()
    expect_text(page, re.compile(r"Run 14 stored"))
    assisted = session.hub.store.runs("paper")[-1]
    figures = assisted.metadata["shared_control"]
    assert assisted.assist and 0 < figures["corrected_share"] <= 1 and 0 < figures["agreement"] <= 1
    # the runs table shows the assisted run's share of corrected steps and agreement
    expect_text(
        page, re.compile(rf"{100 * figures['corrected_share']:.0f}% · {figures['agreement']:.2f}")
    )


def test_flat_out_the_assist_holds_the_chair_to_its_top_speed(page: Page, casl_app: CaslApp):
    name = unique("Top")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    choose(page, "Start pose", "5")  # from start 5 of the paper world the goal is straight ahead
    speed = row(page, "Top speed").locator("input").last
    speed.fill("1")
    speed.press("Enter")
    wait_for(lambda: session.state.speed_fraction == 1.0, what="the top speed")
    field(page, "Safety assist").check()
    expect_text(page, re.compile(r"Safety assist: on"))
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    top = session.state.assist_info().top_speed
    assert top == pytest.approx(math.sqrt(2 * session.config.accel * session.config.lookahead))
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    hold(page, "Forward", lambda: sim.done, timeout=90, what="the end of the run")
    applied_fastest = float(np.max(sim.trajectory()[1][:, 0]))
    assert sim.outcome == "goal" and applied_fastest <= top + 1e-9  # asked for 1.2 m/s


def test_at_the_apps_speed_the_assist_lets_the_chair_into_the_goal_the_runs_reached(
    page: Page, casl_app: CaslApp
):
    """doorway's example runs end in its goal; the assisted chair used to stop 0.1 m short."""
    name = unique("Goal")
    open_profile(page, name)
    choose(page, "World", "doorway")
    session = session_of(casl_app, name)
    wait_for_world(session, "doorway")
    load_examples(page)
    field(page, "Safety assist").check()
    expect_text(page, re.compile(r"Safety assist: on"))
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    choose(page, "Start pose", "2")  # (1, 3), facing the door with the goal behind it
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    hold(page, "Forward", lambda: sim.done, timeout=90, what="the end of the run")
    assert sim.outcome == "goal"
    expect_text(page, re.compile(r"Run 13 stored: success \(goal reached\)"))


def test_after_only_crashes_the_assist_says_what_it_lets_through_and_why(
    page: Page, casl_app: CaslApp
):
    """A new user's first runs all crash: h has seen no safe floor, so the assist lets the chair
    only turn on the spot and move no closer to the red; the readout says so instead of leaving
    the user to wonder why nothing moves, and says what to do."""
    name = unique("Crashes")
    open_profile(page, name)
    session = session_of(casl_app, name)
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    hold(page, "Forward", lambda: session.state.sim.done, timeout=60, what="the crash")
    expect_text(page, re.compile(r"Run 1 stored: failure \(collision\)"))
    field(page, "Safety assist").check()
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    assert session.state.assist_info().note == NO_SAFE_RUN
    expect_text(page, "h knows no safe floor: the assist lets the chair turn on the spot")
