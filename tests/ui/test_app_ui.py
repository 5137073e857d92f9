"""The CASL web app in a real browser: profiles, driving, runs, ranking, refits, tabs, files.

Run with ``python3 -m pytest tests/ui`` (marker ``ui``); the server runs in this process, so the
tests can also look at a tab's server-side session (chair state, scene nodes) to check what the
browser shows is what the app did.
"""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
from playwright.sync_api import Page, expect
from uihelpers import (
    choose,
    expect_text,
    field,
    hold,
    load_examples,
    open_folder,
    open_profile,
    row,
    screen_point,
    session_of,
    start_recording,
    ticks_pass,
    unique,
    wait_for,
)

from app.scene import JOYSTICK_RADIUS
from app.server import CaslApp
from app.tabstate import Mode

pytestmark = pytest.mark.ui


def test_create_profile_shows_it_with_no_runs(page: Page, casl_app: CaslApp):
    name = unique("Ada")
    open_profile(page, name)
    expect_text(page, "Profile created")
    expect_text(page, f"Profile: {name}")
    expect_text(page, re.compile(r"Runs: 0 "))
    expect(page.get_by_role("button", name="Open profile")).to_have_count(0)
    assert casl_app.store.profile_info(name).n_runs == 0


def test_pad_drives_the_chair_and_the_dead_man_stops_it(page: Page, casl_app: CaslApp):
    _, session = start_recording(page, casl_app, "Pad")
    x0 = session.state.sim.state.copy()
    heading = np.array([np.cos(x0[2]), np.sin(x0[2])])

    def ahead() -> float:
        return float((session.state.sim.state[:2] - x0[:2]) @ heading)

    hold(page, "Forward", lambda: ahead() > 0.3, what="the chair to drive 0.3 m")
    wait_for(lambda: session.state.sim.velocity[0] == 0.0, timeout=2.0, what="the chair to stop")
    assert ahead() > 0.3  # drove forward along its heading
    hold(page, "Left", lambda: session.state.sim.state[2] > x0[2] + 0.1, what="the chair to turn")
    wait_for(lambda: session.state.sim.velocity[1] == 0.0, timeout=2.0, what="the turn to stop")
    assert session.state.sim.state[2] > x0[2] + 0.1  # turned anticlockwise
    page.get_by_role("button", name="Discard run").click()
    expect_text(page, "Run discarded: nothing stored.")
    expect_text(page, re.compile(r"Runs: 0 "))


def test_a_run_into_the_obstacle_ends_as_a_stored_failure(page: Page, casl_app: CaslApp):
    _, session = start_recording(page, casl_app, "Crash")
    # Start 1 of the paper world faces the round obstacle: straight ahead is a collision.
    hold(page, "Forward", lambda: session.state.sim.done, what="the collision")
    expect_text(page, re.compile(r"Run 1 stored: failure \(collision\)"))
    expect_text(page, re.compile(r"Runs: 1 \(1 failed"))
    assert session.state.sim.outcome == "collision"
    assert session.world.obstacle_distance([session.state.sim.state[:2]], session.config.radius)[
        0
    ] == pytest.approx(0.0, abs=1e-6)
    runs = session.hub.store.runs("paper")
    assert [r.failed for r in runs] == [True] and runs[0].outcome == "collision"


def test_keys_drive_a_run_to_the_goal_as_a_success(page: Page, casl_app: CaslApp):
    name = unique("Keys")
    open_profile(page, name)
    expect_text(page, re.compile(r"Runs: 0 "))
    choose(page, "Start pose", "5")  # from start 5 of the paper world the goal is straight ahead
    speed = row(page, "Top speed").locator("input").last
    speed.fill("1")
    speed.press("Enter")
    session = session_of(casl_app, name)
    wait_for(lambda: session.state.speed_fraction == 1.0, what="the top speed")
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    page.get_by_text("Keys:").first.click()  # focus out of the number box: keys drive again
    done = page.get_by_text(re.compile(r"Run 1 stored"))
    deadline = time.monotonic() + 25
    while not done.is_visible() and time.monotonic() < deadline:
        page.keyboard.press("i")  # a key latches forward; pressing it again (a repeat) renews it
        ticks_pass(casl_app, 5)
    expect_text(page, re.compile(r"Run 1 stored: success \(goal reached\)"))
    expect_text(page, re.compile(r"Runs: 1 \(0 failed, 1 successful\)"))
    assert session.hub.store.runs("paper")[0].outcome == "goal"
    # the model of this one run is drawn on the floor
    expect_text(page, re.compile(r"model: fit 1 in"))
    wait_for(lambda: session.scene.has_node("/safety/heat"), what="the heat map")


def test_ranking_refits_and_redraws_h(page: Page, casl_app: CaslApp):
    name = unique("Rank")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    view = session.hub.view("paper")
    before = view.product
    fits = view.n_fits
    assert before is not None and session.scene.has_node("/safety/heat")
    assert session.scene.has_node("/safety/zero") and session.scene.has_node("/credit/blamed")
    # rate the newest successful run 5 ...
    expect(field(page, "Rate run")).to_have_value(re.compile(r"^Run \d+ \(.*not rated\)$"))
    row(page, "Felt safety").get_by_role("button", name="5", exact=True).click()
    expect(field(page, "Rate run")).to_have_value(re.compile(r"rated 5\)$"))
    expect_text(page, re.compile(rf"model: fit {fits + 1} in"))
    after = session.hub.view("paper")
    assert after.product is not before
    assert after.last_latency is not None and after.last_latency < 5.0
    # ... another one 2: below 3 (the default, clicked again) is too close, so it is "too close"
    options = [o for o in session.screen.rank.choices if "not rated" in o]
    choose(page, "Rate run", options[-1])
    row(page, "Felt safety").get_by_role("button", name="2", exact=True).click()
    expect(field(page, "Rate run")).to_have_value(re.compile(r"rated 2\)$"))
    row(page, "Too close for me below").get_by_role("button", name="3", exact=True).click()
    # the runs table, in plain words, at a 2's fixed reward
    expect(
        page.locator("td").filter(has_text=re.compile(r"^0\.45 too close$")).first
    ).to_be_visible()
    ratings, comfortable = session.hub.ratings()
    assert sorted(ratings.values()) == [2, 5] and comfortable == 3
    levels = session.hub.view("paper")
    wait_for(
        lambda: session.hub.view("paper").product.drawing.comfort_level is not None,
        what="the comfort level to be drawn",
    )
    assert levels.product is not None


def test_reload_comes_back_to_the_same_profile_and_world(page: Page, casl_app: CaslApp):
    name = unique("Reload")
    open_profile(page, name)
    choose(page, "World", "doorway")
    expect(field(page, "World")).to_have_value("doorway")
    first = session_of(casl_app, name)
    wait_for(
        lambda: first.world.name == "doorway" and first.state.mode is Mode.IDLE,
        what="the world switch",
    )
    storage_session = first.storage_session
    page.reload()
    expect_text(page, "Welcome back")
    expect_text(page, f"Profile: {name}")
    expect(field(page, "World")).to_have_value("doorway")
    expect(page.get_by_role("button", name="Open profile")).to_have_count(0)
    wait_for(lambda: session_of(casl_app, name) is not first, what="the new tab's session")
    # the new tab resumes the same storage session once it has reopened the world
    wait_for(
        lambda: session_of(casl_app, name).storage_session == storage_session,
        what="the resumed storage session",
    )


def test_another_profile_in_a_second_tab_sees_none_of_the_runs(new_page, casl_app: CaslApp):
    a, b = new_page(), new_page()
    first, second = unique("First"), unique("Second")
    open_profile(a, first)
    load_examples(a)
    open_profile(b, second)
    expect_text(b, re.compile(r"Runs: 0 "))
    expect_text(b, "No runs yet.")
    other = session_of(casl_app, second)
    assert not other.scene.has_node("/runs/all") and not other.scene.has_node("/safety/heat")
    assert other.hub.store.runs() == []
    expect_text(a, re.compile(r"Runs: 12 "))


def test_two_tabs_on_one_profile_stay_consistent_and_pins_are_checked(new_page, casl_app: CaslApp):
    a, b = new_page(), new_page()
    name = unique("Shared")
    open_profile(a, name, pin="2468")
    expect_text(a, "Profile created")
    open_profile(b, name, pin="1111")
    expect_text(b, re.compile(r"wrong PIN .* 4 more tries"))
    field(b, "PIN").fill("2468")
    b.get_by_role("button", name="Open profile").click()
    expect_text(b, f"Profile: {name}")
    load_examples(a)
    expect_text(b, re.compile(r"Runs: 12 "))  # the other tab updates without a reload
    expect_text(b, re.compile(r"model: fit \d+ in"))


def test_hostile_profile_names_are_refused_or_shown_as_plain_text(new_page, casl_app: CaslApp):
    page = new_page()
    hostile = '<img src=x onerror="window.__pwned = 1">'
    open_profile(page, hostile)
    expect_text(page, "Profile not opened")
    expect_text(page, re.compile(r"'<' is not allowed"))
    assert page.evaluate("window.__pwned") is None
    assert page.locator("img[src=x]").count() == 0
    # a valid name that markdown would turn into emphasis is shown exactly as typed
    tricky = f"Eve _admin_ {unique('x').split()[-1]}"
    open_profile(page, tricky)
    expect_text(page, f"Profile: {tricky}")
    assert page.locator("em", has_text="admin").count() == 0
    other = new_page()
    expect_text(other, re.compile(re.escape(tricky)))  # in the list of existing profiles, as text
    assert other.locator("em", has_text="admin").count() == 0


def test_safety_assist_corrects_the_command_and_marks_the_run(page: Page, casl_app: CaslApp):
    name = unique("Assist")
    open_profile(page, name)
    load_examples(page)
    field(page, "Safety assist").check()
    expect_text(page, re.compile(r"Safety assist: on"))
    page.get_by_role("button", name="Start run").click()
    expect_text(page, re.compile(r"^Recording"))
    session = session_of(casl_app, name)
    # straight at the obstacle, as in the failure test, until the filter has corrected a while
    hold(
        page,
        "Forward",
        lambda: session.state.sim.done or session.state.assist_info().corrected > 25,
        what="the assist to correct",
    )
    expect_text(page, re.compile(r"Safety assist: .*corrected [1-9]\d*% of this run"))
    assert session.state.assist_info().corrected > 0
    if session.state.mode is Mode.RECORDING:
        page.get_by_role("button", name="Stop run").click()
    expect_text(page, re.compile(r"Run 13 stored"))
    run = session.hub.store.runs("paper")[-1]
    assert run.assist is True and run.metadata["corrected_steps"] > 0


def test_replay_and_layer_switches(page: Page, casl_app: CaslApp):
    name = unique("Replay")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    open_folder(page, "Replay", "Replay run")
    choose(page, "Replay run", "Run 9 (goal)")  # 13.5 s long: still playing when stopped
    said = page.get_by_text(re.compile(r"^Replay (stopped\.|of run 9 finished)")).first
    # On a loaded machine the Stop click has reached the server only after the 13.5 s replay had
    # ended (seen once): then the stop was not tried, so the replay is played again.
    for _ in range(3):
        page.get_by_role("button", name="Replay", exact=True).click()
        expect_text(page, re.compile(r"Replaying run 9"))
        wait_for(lambda: session.scene.has_node("/runs/live"), what="the replayed path")
        page.get_by_role("button", name="Stop replay").click()
        expect(said, "the replay neither stopped nor finished").to_be_visible()
        if said.inner_text() == "Replay stopped.":
            break
    assert said.inner_text() == "Replay stopped.", "each replay had ended before its Stop click"
    assert session.state.mode is Mode.IDLE
    open_folder(page, "Layers", "Heat map of h")
    field(page, "Heat map of h").uncheck()
    wait_for(lambda: not session.scene.visible["heat"], what="the heat layer off")
    assert session.scene._nodes["/safety/heat"].visible is False
    field(page, "Blamed / exonerated samples").uncheck()
    wait_for(lambda: session.scene._nodes["/credit/blamed"].visible is False, what="credit off")
    field(page, "Heat map of h").check()
    wait_for(lambda: session.scene._nodes["/safety/heat"].visible is True, what="the heat layer on")


def test_download_then_upload_a_dataset_and_refuse_a_bad_file(
    new_page, casl_app: CaslApp, tmp_path
):
    a = new_page()
    open_profile(a, unique("Giver"))
    load_examples(a)
    open_folder(a, "Files", "Download dataset")
    with a.expect_download() as download:
        a.get_by_role("button", name="Download dataset").click()
    path = tmp_path / "data.json"
    download.value.save_as(path)
    data = json.loads(path.read_text())
    assert data["format"] == "casl.dataset/v1" and len(data["demonstrations"]) == 12
    with a.expect_download() as download:
        a.get_by_role("button", name="Download model").click()
    model = json.loads(download.value.path().read_text())
    assert model["format"] == "casl.model/v2"

    b = new_page()
    name = unique("Taker")
    open_profile(b, name)
    expect_text(b, re.compile(r"Runs: 0 "))
    open_folder(b, "Files", "Upload dataset")
    bad = tmp_path / "bad <img src=y>.json"
    bad.write_text('{"format": "casl.dataset/v1", "dt": 0.05, "demonstrations": [{"id": "a"}]}')
    b.locator("input[type=file]").set_input_files(bad)
    expect_text(b, re.compile(r"Upload refused: nothing imported from bad <img src=y>\.json"))
    assert b.locator("img[src=y]").count() == 0
    expect_text(b, re.compile(r"Runs: 0 "))
    b.locator("input[type=file]").set_input_files(path)
    expect_text(b, "Dataset imported")
    expect_text(b, re.compile(r"Runs: 12 "))
    assert len(casl_app.store.open_profile(name).runs("paper")) == 12


def test_a_tab_closed_mid_run_is_torn_down_and_the_server_keeps_going(
    page: Page, casl_app: CaslApp
):
    name, session = start_recording(page, casl_app, "Vanish")
    hold(page, "Forward", lambda: session.state.sim.t > 0.3, what="the chair to drive")
    page.close()
    wait_for(lambda: session.id not in casl_app.sessions, timeout=5.0, what="the session teardown")
    assert session.state.mode is Mode.CLOSED and session.hub.n_subscribers == 0
    ticks = casl_app.ticks
    wait_for(lambda: casl_app.ticks > ticks + 10, what="the tick to go on")
    assert casl_app.store.open_profile(name).runs() == []  # the unfinished run was not stored


def test_dragging_the_joystick_drives_forward_and_letting_go_stops(page: Page, casl_app: CaslApp):
    _, session = start_recording(page, casl_app, "Stick")
    cx, cy, _ = session.scene.joystick.position
    camera = session.client.camera
    framed = session.scene.camera_position
    wait_for(
        lambda: np.allclose(camera.position, framed, atol=0.1),
        what="the browser to report the top-down camera",
    )
    start = screen_point(page, session, (cx, cy, 0.04))
    ahead = screen_point(page, session, (cx, cy + 0.8 * JOYSTICK_RADIUS, 0.04))  # "up" on the puck
    x0 = session.state.sim.state.copy()
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move((start[0] + ahead[0]) / 2, (start[1] + ahead[1]) / 2, steps=4)
    page.mouse.move(*ahead, steps=4)
    forward = np.array([np.cos(x0[2]), np.sin(x0[2])])
    try:
        wait_for(
            lambda: (session.state.sim.state[:2] - x0[:2]) @ forward > 0.3,
            what="the chair to drive 0.3 m",
        )
    finally:
        page.mouse.up()
    wait_for(lambda: session.state.sim.velocity[0] == 0.0, timeout=2.0, what="the chair to stop")
    assert session.drive.command() == (0.0, 0.0)


def test_switch_profile_goes_back_to_the_profile_screen_and_forgets_the_tab(
    page: Page, casl_app: CaslApp
):
    name = unique("Leaver")
    open_profile(page, name)
    expect_text(page, f"Profile: {name}")
    page.get_by_role("button", name="Switch profile").click()
    expect(page.get_by_role("button", name="Open profile")).to_be_visible()
    expect(page.get_by_text(f"Profile: {name}")).to_have_count(0)
    page.reload()
    expect(page.get_by_role("button", name="Open profile")).to_be_visible()
    expect(page.get_by_text("Welcome back")).to_have_count(0)
