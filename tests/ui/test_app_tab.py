"""A tab's state in a real browser: a world change, a profile switch or a reload during a run, a
stopped run, deleting a run, a refused upload, and a server shared beyond loopback."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Page, expect
from uihelpers import (
    choose,
    drive_a_little,
    expect_text,
    field,
    load_examples,
    open_folder,
    open_profile,
    row,
    session_of,
    start_recording,
    ticks_pass,
    unique,
    wait_for,
)

from app.server import CaslApp
from app.tabstate import Mode

pytestmark = pytest.mark.ui


def test_a_world_change_while_recording_stores_the_run_and_frees_the_controls(
    page: Page, casl_app: CaslApp
):
    name, session = start_recording(page, casl_app, "Hopper")
    drive_a_little(page, session)
    choose(page, "World", "doorway")
    expect_text(page, "Run stored as stopped")
    expect_text(page, re.compile("you changed the world to doorway"))
    expect(field(page, "World")).to_have_value("doorway")
    expect(page.get_by_role("button", name="Start run")).to_be_enabled()
    expect(page.get_by_role("button", name="Stop run")).to_be_disabled()
    expect(page.get_by_role("button", name="Discard run")).to_be_disabled()
    runs = casl_app.store.open_profile(name).runs()
    assert [(r.world, r.outcome) for r in runs] == [("paper", "stopped")]
    expect_text(  # why it stopped: not "stopped by you"
        page, re.compile(r"^In world paper: Run 1 stored: stopped because you changed the world")
    )
    page.get_by_role("button", name="Start run").click()  # the old code jammed here
    expect_text(page, re.compile(r"^Recording: waiting for your first command"))
    assert session.state.mode is Mode.RECORDING and session.world.name == "doorway"


def test_switch_profile_during_a_run_stores_it_and_says_so(page: Page, casl_app: CaslApp):
    name, session = start_recording(page, casl_app, "Switcher")
    drive_a_little(page, session)
    page.get_by_role("button", name="Switch profile").click()
    expect_text(page, "Run stored as stopped")
    expect(page.get_by_role("button", name="Open profile")).to_be_visible()
    wait_for(lambda: len(casl_app.store.open_profile(name).runs()) == 1, what="the run stored")
    assert session.state.mode is Mode.LOGIN


def test_a_reload_during_a_run_discards_it_and_the_reloaded_tab_says_so(
    page: Page, casl_app: CaslApp
):
    name, session = start_recording(page, casl_app, "Reloader")
    drive_a_little(page, session)
    page.reload()
    expect_text(page, "Welcome back")
    expect_text(page, re.compile("The run you were recording was discarded"))
    expect(page.get_by_role("button", name="Start run")).to_be_enabled()
    assert casl_app.store.open_profile(name).runs() == []


def test_a_stopped_run_is_neither_success_nor_failure_until_rated(
    page: Page, casl_app: CaslApp, shot
):
    _, session = start_recording(page, casl_app, "Stopper")
    expect_text(page, re.compile("waiting for your first command"))
    ticks_pass(casl_app, 50)  # a second standing still at the start: not part of the run
    assert session.state.sim.t == 0.0
    k0 = casl_app.ticks  # the app's own clock from here (no wall-clock rate)
    drive_a_little(page, session, 0.5)
    page.get_by_role("button", name="Stop run").click()
    k1 = casl_app.ticks
    expect_text(page, re.compile(r"Run 1 stored: stopped by you after \d\.\d s\. Not in the fit"))
    expect_text(page, re.compile(r"Runs: 1 \(0 failed, 0 successful, 1 stopped, not in the fit\)"))
    expect_text(page, "not in fit")
    run = session.hub.store.runs("paper")[0]
    assert run.outcome == "stopped" and session.hub.store.dataset("paper").demonstrations == []
    # the run's clock started with the first command: its samples are the ticks since, give or
    # take the stop's way to the server (25 ticks), not the 50 or more stood still before
    assert run.n_samples - 1 <= (k1 - k0) + 25
    row(page, "Felt safety").get_by_role("button", name="4", exact=True).click()
    expect_text(page, re.compile(r"Runs: 1 \(0 failed, 1 successful\)"))
    expect_text(page, re.compile(r"model: fit \d+ in"))
    shot(page, "stopped-run-rated")


def test_delete_run_asks_first_then_removes_it_everywhere_and_in_the_history(
    page: Page, casl_app: CaslApp
):
    name = unique("Deleter")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    newest = session.hub.store.runs("paper")[-1]
    choose(
        page,
        "Run to delete",
        next(label for label in session.screen.rank.delete_choices if label.startswith("Run 12 ")),
    )
    page.get_by_role("button", name="Delete run").click()
    expect_text(page, re.compile(r"Delete Run 12 .*\?"))  # asks first; nothing gone yet
    row(page, "Delete it?").get_by_role("button", name="Keep it", exact=True).click()
    expect(row(page, "Delete it?")).to_be_hidden()
    assert len(session.hub.store.runs("paper")) == 12
    page.get_by_role("button", name="Delete run").click()
    row(page, "Delete it?").get_by_role("button", name="Yes, delete", exact=True).click()
    expect_text(page, "Run deleted")
    expect_text(page, re.compile(r"Runs: 11 "))
    assert [r.id for r in session.hub.store.runs("paper")][-1] != newest.id
    assert [h.kind for h in session.hub.store.ranking_history()] == ["deleted"]


def test_an_upload_with_other_dynamics_is_refused_and_the_database_is_unchanged(
    page: Page, casl_app: CaslApp, tmp_path: Path, shot
):
    name = unique("Guard")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    data = session.hub.store.export_dataset(world="paper").to_json_dict()
    data["dynamics_params"] = {**data["dynamics_params"], "lookahead": 0.5}
    for d in data["demonstrations"]:
        d["id"] = "other-" + d["id"]
    path = tmp_path / "lookahead-0.5.json"
    path.write_text(json.dumps(data))
    before = [(r.id, r.name) for r in session.hub.store.runs()]
    open_folder(page, "Files", "Upload dataset")
    page.locator("input[type=file]").set_input_files(path)
    expect_text(
        page,
        re.compile(
            r"✖ Upload refused: nothing imported from lookahead-0\.5\.json\..*"
            r"lookahead 0\.5, not 0\.3.*share one model"
        ),
    )
    expect_text(page, re.compile(r"Runs: 12 "))
    assert [(r.id, r.name) for r in session.hub.store.runs()] == before
    assert len(session.hub.store.dataset("paper").demonstrations) == 12  # the world still loads
    shot(page, "upload-refused")


def test_a_server_shared_beyond_loopback_lists_no_profiles_and_new_ones_need_a_pin(
    new_page, tmp_path: Path, casl_app: CaslApp
):
    casl_app.store.create_profile(unique("Kiosk"))
    local = new_page()
    expect_text(
        local, re.compile(r"Existing profiles: .*Kiosk")
    )  # loopback: a lab kiosk lists them

    shared = CaslApp(host="0.0.0.0", port=0, db=tmp_path / "shared.db", fit_processes=False)
    try:
        secret = "Secret Sam"
        shared.store.create_profile(secret)
        page = new_page(url=f"http://127.0.0.1:{shared.port}")
        expect_text(page, re.compile("profile names are not listed"))
        assert page.get_by_text(secret).count() == 0
        open_profile(page, "Newcomer")
        expect_text(page, "Profile not opened")
        expect_text(page, re.compile("choose a PIN"))
        with pytest.raises(casl_errors().ProfileNotFound):
            shared.store.profile_info("Newcomer")
        open_profile(page, "Newcomer", pin="8642")
        expect_text(page, "Profile created")
        assert shared.store.profile_info("Newcomer").has_pin
    finally:
        shared.close()


def casl_errors():
    import casl.core.errors

    return casl.core.errors


def test_a_tap_of_j_turns_a_few_degrees_and_repeats_keep_turning(page: Page, casl_app: CaslApp):
    _, session = start_recording(page, casl_app, "Tapper")
    page.get_by_text("Keys:").first.click()  # focus on the page, not a field
    h0 = session.state.sim.state[2]
    page.keyboard.press("j")
    wait_for(
        lambda: session.state.sim.t > 0 and session.state.sim.velocity[1] == 0.0,
        what="the tap's turn to end",
    )
    tap = np.degrees(session.state.sim.state[2] - h0)
    assert 1.0 < tap < 15.0  # the old 0.7 s latch turned about 50 degrees
    h1 = session.state.sim.state[2]
    for _ in range(12):  # a held key: key-down, then the keyboard's repeats (Playwright sends none)
        page.keyboard.press("j")
        ticks_pass(casl_app, 2)
    wait_for(lambda: session.state.sim.velocity[1] == 0.0, what="the held turn to end")
    held = np.degrees(np.angle(np.exp(1j * (session.state.sim.state[2] - h1))))  # wrapped
    assert held > 2 * tap
