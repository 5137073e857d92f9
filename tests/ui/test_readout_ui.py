"""The *Safety assist* readout in the browser: while the assist cuts Forward it shows what was
asked and what the chair did in a step it executed; a world change starts it afresh (in a world
never driven, on the profile's margins); a run the time limit ends is shown as timed out, not as a
success; and where the assist holds the chair it names the way out, which gets the chair out (a
start in red, cluttered's corridor) and it never says "not correcting" while the command is cut."""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Page
from uihelpers import (
    choose,
    expect_text,
    field,
    hold,
    load_examples,
    open_folder,
    open_profile,
    row,
    session_of,
    ticks_pass,
    unique,
    wait_for,
    wait_for_world,
)

from app.drive import Direction
from app.readout import TOLERANCE, ExecutedStep
from app.server import CaslApp
from app.session import Session
from casl.data.world import World
from casl.simulation.drivers import scripted_dataset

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
    wait_for_world(session, "doorway")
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


# The way out the readout names (app.readout.way_out_words), and the pad button that does it.
WAY_KEYS = {
    "turn left to get out": "Left",
    "turn right to get out": "Right",
    "back up to get out": "Reverse",
}


def named_way(session: Session) -> str | None:
    """The way out (of :data:`WAY_KEYS`) the tab's readout names now, if any."""
    content = session.screen.drive.gui_assist_status.content
    return next((words for words in WAY_KEYS if f"**{words}**" in content), None)


def drive_by_the_readout(
    page: Page, session: Session, *, far: float, timeout: float
) -> list[tuple[str, str]]:
    """Hold Forward (as the pad does, from a thread: see the first test) and, whenever the
    readout names a way out, read it off the browser, let go and press the pad button it names
    for 0.3 s of the run, then go on: until the run ends or the chair is ``far`` [m] from its
    start. Returns what the browser showed at each way out, with the words it named."""
    sim = session.state.sim
    start = sim.state[:2].copy()
    shown: list[tuple[str, str]] = []
    resumed = 0.0

    def out_or_held() -> bool:
        return (
            sim.done
            or np.hypot(*(sim.state[:2] - start)) >= far
            or (sim.t >= resumed + 0.4 and named_way(session) is not None)  # a fresh readout
        )

    while not (sim.done or np.hypot(*(sim.state[:2] - start)) >= far):
        assert len(shown) < 12, f"still held after {len(shown)} ways out: {shown}"
        with holding(session, "forward"):
            wait_for(out_or_held, timeout=timeout, what="the chair out, or a way out named")
            if sim.done or named_way(session) is None:
                continue
            seen: list[str] = []

            def browser_names_one(seen: list[str] = seen) -> bool:
                seen.append(readout(page))
                # or the tab's readout names none any more: Forward got through again
                return any(w in seen[-1] for w in WAY_KEYS) or named_way(session) is None

            try:
                wait_for(browser_names_one, timeout=60, what="the browser to show a way out")
            except AssertionError as exc:
                raise AssertionError(f"{exc}; it showed {seen[-3:]}") from None
            if not any(w in seen[-1] for w in WAY_KEYS):
                continue  # the chair drives on with Forward held: no way out to follow
            words = next(w for w in WAY_KEYS if w in seen[-1])
            shown.append((words, seen[-1]))
        t0 = sim.t
        hold(page, WAY_KEYS[words], lambda t=t0: sim.done or sim.t >= t + 0.3, timeout=60)
        resumed = sim.t
    return shown


def upload_runs(page: Page, path: Path, world: str, runs: list) -> None:
    """Upload ``runs`` of ``world`` as a dataset file through *Upload dataset*."""
    dataset = scripted_dataset(World.load(world), n_runs=0).model_copy(
        update={"demonstrations": runs}
    )
    path.write_text(json.dumps(dataset.to_json_dict()))
    open_folder(page, "Files", "Upload dataset")
    page.locator("input[type=file]").set_input_files(path)


CUT_READOUTS = ("Safety assist: correcting · ", "Safety assist: no safe input here · ")


def record_readouts(session: Session) -> list[tuple[ExecutedStep | None, str]]:
    """Every step the tab's readout is drawn for, with the markdown drawn: the real readout,
    recorded as it is shown."""
    drawn: list[tuple[ExecutedStep | None, str]] = []
    drive = session.screen.drive
    show = drive.show_assist

    def recording_show(step: ExecutedStep | None) -> None:
        show(step)
        drawn.append((step, drive.gui_assist_status.content))

    drive.show_assist = recording_show
    return drawn


def assert_names_a_step_it_executed(session: Session, text: str) -> None:
    """``text`` (a readout the browser showed) names a step of the run, one the assist cut: as
    correcting, or, where no input met every row (a chair too fast to brake within a step, say;
    which steps those are depends on the browser's timing), as no safe input."""
    asked_v, asked_w, done_v, done_w = (float(g) for g in SHOWN.search(text).groups())
    applied = session.state.sim.trajectory()[1]
    executed = np.flatnonzero(np.all(np.abs(applied - [done_v, done_w]) <= TOLERANCE, axis=1))
    assert executed.size > 0, f"{text!r} names no step of the run"
    assert max(abs(asked_v - done_v), abs(asked_w - done_w)) > TOLERANCE
    assert text.startswith(CUT_READOUTS) and "not correcting" not in text


def test_from_a_start_in_red_the_readout_names_the_way_out_and_it_gets_the_chair_out(
    page: Page, casl_app: CaslApp, tmp_path: Path
):
    """Issue 26: a profile whose one run went from start 1 to the goal; paper's start 2, beside
    that corridor, is red (the prior: no run passed there). Forward is held there; the readout
    says which way gets the chair out, and pressing that button and Forward drives it out."""
    name = unique("Red start")
    open_profile(page, name)
    expect_text(page, re.compile(r"Runs: 0 "))
    session = session_of(casl_app, name)
    careful = scripted_dataset(World.load("paper"), n_runs=1, seed=2).demonstrations
    upload_runs(page, tmp_path / "one-careful-run.json", "paper", careful)
    expect_text(page, re.compile(r"Runs: 1 "))
    field(page, "Safety assist").check()
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    start = World.load("paper").starts[1]
    model = session.hub.view("paper").product.model
    assert model.h([[start.x, start.y]])[0] < 0.0  # a start in red
    choose(page, "Start pose", "2")
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    shown = drive_by_the_readout(page, session, far=2.0, timeout=60)
    assert shown, "the chair was never held: no way out to name"
    first_words, first_text = shown[0]
    assert first_words in ("turn left to get out", "turn right to get out")
    assert_names_a_step_it_executed(session, first_text)
    assert sim.outcome != "collision" and sim.min_clearance >= 0.0
    assert sim.outcome == "goal" or np.hypot(sim.state[0] - start.x, sim.state[1] - start.y) >= 2.0


def test_forward_alone_at_papers_obstacle_is_turned_round_it_and_the_readout_says_so(
    page: Page, casl_app: CaslApp, tmp_path: Path
):
    """Issue 26: with 12 scripted runs of paper (seed 1), Forward from start 2 heads straight at
    the obstacle's middle. The points carried ahead ask opposite turns, and the assist used to
    hold the chair there for as long as Forward was held; now it turns the chair toward the way
    out (``FilterConfig.steer_when_held``), the browser says so, and Forward alone reaches the
    goal."""
    name = unique("Turned round")
    open_profile(page, name)
    session = session_of(casl_app, name)
    runs = scripted_dataset(World.load("paper"), n_runs=12, seed=1).demonstrations
    upload_runs(page, tmp_path / "twelve-runs.json", "paper", runs)
    expect_text(page, re.compile(r"Runs: 12 "))
    field(page, "Safety assist").check()
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    choose(page, "Start pose", "2")
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    drawn = record_readouts(session)
    seen: list[str] = []

    def turning_shown() -> bool:
        seen.append(readout(page))
        return sim.done or re.match(r"Safety assist: turning (left|right) to get out", seen[-1])

    with holding(session, "forward"):
        wait_for(turning_shown, timeout=120, what="the browser to say the assist turns the chair")
        wait_for(lambda: sim.done, timeout=120, what="the run to end with Forward held")
    assert sim.outcome == "goal" and sim.min_clearance > 0.0
    turned = [(s, text) for s, text in drawn if s is not None and s.result.steered is not None]
    assert turned, "the assist never turned the chair: the case did not arise"
    step, text = turned[0]
    assert text.startswith(f"Safety assist: **turning {step.result.steered} to get out** · ")
    # braking at the chair's bounded rate, turning that way
    assert step.asked == (pytest.approx(0.72), 0.0) and step.done[0] < 0.72
    assert step.done[1] * (1 if step.result.steered == "left" else -1) > 0.0
    assert re.match(r"Safety assist: turning (left|right) to get out · asked speed 0.72", seen[-1])


def test_in_clutters_corridor_the_chair_moves_on_and_not_correcting_is_never_said_while_cut(
    page: Page, casl_app: CaslApp
):
    """Issue 26: in cluttered, from start 2, Forward alone leaves the chair held in the corridor
    beside the first round obstacle (there it read "not correcting (h = 0.40)" while nothing
    moved for 60 s). Every readout drawn says "not correcting" only for a step done as asked;
    the way out it names takes the chair on."""
    name = unique("Corridor")
    open_profile(page, name)
    choose(page, "World", "cluttered")
    session = session_of(casl_app, name)
    wait_for_world(session, "cluttered")
    load_examples(page)
    drawn = record_readouts(session)
    field(page, "Safety assist").check()
    wait_for(lambda: session.state.assist_info().ready, timeout=60, what="the assist's model")
    choose(page, "Start pose", "2")
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    sim = session.state.sim
    shown = drive_by_the_readout(page, session, far=4.0, timeout=90)
    assert sim.outcome != "collision" and sim.min_clearance >= 0.0
    assert shown, "the chair was never held here: the case did not arise"
    for _, text in shown:
        assert_names_a_step_it_executed(session, text)
    steps = [(s, c) for s, c in drawn if s is not None and s.result is not None]
    cut = [
        c
        for s, c in steps
        if s.result.active
        or abs(s.asked[0] - s.done[0]) > TOLERANCE
        or abs(s.asked[1] - s.done[1]) > TOLERANCE
    ]
    assert cut and all("not correcting" not in c for c in cut)
