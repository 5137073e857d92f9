"""The *Safety assist* readout in the browser: while the assist cuts Forward it shows what was
asked and what the chair did in a step it executed; a world change starts it afresh (in a world
never driven, on the profile's margins); and a run the time limit ends is shown as timed out,
not as a success."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from playwright.sync_api import Page
from uihelpers import (
    expect_text,
    field,
    load_examples,
    open_profile,
    row,
    session_of,
    ticks_pass,
    unique,
    wait_for,
)

from app.drive import Direction
from app.readout import TOLERANCE
from app.server import CaslApp
from app.session import Session
from app.tabstate import Mode

pytestmark = pytest.mark.ui

SHOWN = re.compile(
    r"asked speed (-?\d+\.\d\d) m/s, turn (-?\d+\.\d\d) rad/s; "
    r"done (-?\d+\.\d\d) m/s, (-?\d+\.\d\d) rad/s"
)


CUT_MD = "Safety assist: **correcting** · "  # the readout's markdown while the assist cuts


@contextmanager
def holding(session: Session, direction: Direction) -> Iterator[None]:
    """Hold a pad direction as a pressed pad button does: ``DriveInput.hold`` every 50 ms."""
    done = threading.Event()

    def press() -> None:
        while not done.is_set():
            session.drive.hold(direction)
            done.wait(0.05)

    thread = threading.Thread(target=press, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        session.drive.release(direction)


def choose_slowly(page: Page, label: str, option: str) -> None:
    """:func:`uihelpers.choose` with room for a page that a loaded machine keeps busy for long."""
    field(page, label).click(timeout=120_000)
    page.get_by_role("option", name=option, exact=True).click(timeout=120_000)


def readout(page: Page) -> str:
    """The text of the *Safety assist* readout as the browser shows it."""
    return page.locator("p", has_text=re.compile(r"^Safety assist:")).first.inner_text()


def test_the_readout_shows_the_step_the_assist_cut_and_starts_afresh_in_a_new_world(
    page: Page, casl_app: CaslApp, shot
):
    name = unique("Readout")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    field(page, "Safety assist").click()  # the server's state says when it is on
    wait_for(lambda: session.state.assist_info().on, timeout=60, what="the assist switched on")
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    expect_text(page, re.compile(r"^Safety assist: on$"))
    # At 0.3 of the top speed the chair takes 27 s to pass the obstacle: long enough to read
    # the page a few times while the assist cuts (each read takes seconds on a loaded machine).
    speed = row(page, "Top speed").locator("input").last
    speed.fill("0.3")
    speed.press("Enter")
    wait_for(lambda: session.state.speed_fraction == 0.3, what="the top speed")
    # Start 1 of the paper world faces the round obstacle: the assist steers Forward round it.
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    drive = session.screen.drive
    # Forward is held as the pad's on_hold does (DriveInput.hold every 50 ms) from a thread of
    # the test: reading the page from Playwright stalls the page's own hold timer on a loaded
    # machine, and this test is about what the browser shows, not how the press arrives.
    with holding(session, "forward"):
        wait_for(
            lambda: sim.done or drive.gui_assist_status.content.startswith(CUT_MD),
            timeout=60,
            what="the assist to cut Forward",
        )
        assert not sim.done, f"the run ended ({sim.outcome}) before the assist cut"
        seen: list[str] = []  # what the browser showed, read until it shows a cut

        def browser_shows_a_cut() -> bool:
            seen.append(readout(page))
            return seen[-1].startswith("Safety assist: correcting")

        wait_for(browser_shows_a_cut, timeout=90, what="the browser to show a cut")
        text = seen[-1]
    assert text.startswith("Safety assist: correcting · "), text
    asked_v, asked_w, done_v, done_w = (float(g) for g in SHOWN.search(text).groups())
    assert (asked_v, asked_w) == (round(0.3 * session.config.v_max, 2), 0.0)  # Forward
    # What it says was done is a step the chair executed, and that step was not what was asked.
    applied = sim.trajectory()[1]
    executed = np.flatnonzero(np.all(np.abs(applied - [done_v, done_w]) <= TOLERANCE, axis=1))
    assert executed.size > 0, f"{text!r} names no step of the run"
    assert max(abs(asked_v - done_v), abs(asked_w - done_w)) > TOLERANCE
    assert "not correcting" not in text and "% of this run" in text

    # A world change while recording: the run is stored as stopped, the readout starts afresh.
    choose_slowly(page, "World", "doorway")
    wait_for(
        lambda: session.world.name == "doorway" and session.state.mode is Mode.IDLE,
        what="the world switch",
    )
    # doorway was never driven: h there is the profile's margins, from its runs in paper
    wait_for(lambda: session.state.assist_info().ready, timeout=90, what="doorway's margins")
    expect_text(page, re.compile(r"h from your runs in paper"))
    expect_text(page, re.compile(r"^Safety assist: on$"))
    ticks_pass(casl_app, 30)  # no late tick of the old run writes over it
    assert readout(page) == "Safety assist: on"
    choose_slowly(page, "World", "paper")
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="paper's model again")
    expect_text(page, re.compile(r"^Safety assist: on$"))  # nothing of the last run carried
    shot(page, "assist-readout-after-world-change")


def test_a_run_the_time_limit_ends_is_shown_as_timed_out(page: Page, casl_app: CaslApp):
    name = unique("Held")
    open_profile(page, name)
    expect_text(page, re.compile(r"Runs: 0 "))
    session = session_of(casl_app, name)
    session.state.time_limit = 1.0  # [s] the app's is 180 s: the same ending, sooner
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    hold_left = page.get_by_role("button", name="Left", exact=True)
    hold_left.scroll_into_view_if_needed()
    box = hold_left.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()  # turns on the spot until the limit
    try:
        wait_for(lambda: session.state.sim.done, timeout=60, what="the time limit")
    finally:
        page.mouse.up()
    expect_text(page, re.compile(r"Run 1 stored: timed out after 1\.0 s\. Not in the fit unless"))
    expect_text(page, re.compile(r"Runs: 1 \(0 failed, 0 successful, 1 timed out, not in the fit"))
    expect_text(page, "timed out")  # the runs table's result
    (run,) = session.hub.store.runs("paper")
    assert run.outcome == "timeout" and session.hub.store.dataset("paper").demonstrations == []
