"""Ratings mean what the person says, in a real browser: a low rating stays below the unrated runs,
the compare prompt asks only about runs of one rating and names them as the app does, the words
are plain, notices fade while errors stay, and a refused upload shows no "uploaded successfully"."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from playwright.sync_api import Page, expect
from uihelpers import (
    choose,
    expect_text,
    load_examples,
    open_folder,
    open_profile,
    row,
    session_of,
    unique,
    wait_for,
)

from app.server import CaslApp
from app.viser_compat import UPLOAD_TOAST

pytestmark = pytest.mark.ui


def table_rows(page: Page) -> dict[str, list[str]]:
    """The runs table: run number -> its cells."""
    table = page.locator("table").first
    out = {}
    for tr in table.locator("tr").all()[1:]:
        cells = [c.strip() for c in tr.locator("td").all_inner_texts()]
        out[cells[0]] = cells
    return out


def test_a_run_rated_too_close_stays_below_the_unrated_runs(page: Page, casl_app: CaslApp, shot):
    name = unique("Absolute")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    runs = session.hub.view("paper").runs
    first = next(r for r in runs if not r.failed)
    other = next(r for r in runs if not r.failed and r.id != first.id)
    choose(
        page, "Rate run", next(k for k, v in session.screen.rank.choices.items() if v == first.id)
    )
    row(page, "Felt safety").get_by_role("button", name="2", exact=True).click()
    wait_for(lambda: table_rows(page)[str(first.number)][5] == "2", what="the rating in the table")
    cells = table_rows(page)
    assert cells[str(first.number)][6] == "0.45 too close"  # a 2 is "too close", by default
    assert cells[str(other.number)][6] == "0.80 safe"  # unrated: counts as a 3, above the 2
    assert not any("semisafe" in c[6] for c in cells.values())
    shot(page, "rated-too-close")


def test_the_compare_prompt_asks_only_about_runs_of_one_rating_named_as_the_app_names_them(
    page: Page, casl_app: CaslApp, shot
):
    name = unique("Asker")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    hub, world = session.hub, session.world
    ok = [r.id for r in hub.view("paper").runs if not r.failed]
    hub.rate(world, ok[0], 2)
    hub.rate(world, ok[1], 5)
    assert hub.fits.wait_idle(60)
    wait_for(lambda: hub.view("paper").product is not None, what="a model")
    assert session.screen.rank.question is None  # a 2 and a 5: the ratings say it already
    expect(row(page, "Which felt safer?")).to_be_hidden()
    for run_id in ok[2:]:
        hub.rate(world, run_id, 3)
    wait_for(
        lambda: hub.fits.wait_idle(1.0) and session.screen.rank.question is not None,
        timeout=60,
        what="a compare question about two runs rated 3",
    )
    a, b = session.screen.rank.question
    ratings, _ = hub.ratings()
    assert ratings[a] == ratings[b] == 3
    numbers = {r.id: r.number for r in hub.view("paper").runs}
    prompt = re.compile(
        rf"Compare: you rated Run {numbers[a]} and Run {numbers[b]} both 3 \(all right\)"
    )
    expect_text(page, prompt)
    assert page.get_by_text(re.compile(r"run-\d|close \(\d\.\d\d")).count() == 0
    shot(page, "compare-same-rating")
    row(page, "Which felt safer?").get_by_role("button", name="A", exact=True).click()
    expect_text(page, f"Run {numbers[a]} felt safer than Run {numbers[b]}; the model refits.")
    wait_for(
        lambda: hub.store.ranking().kind == "ratings" and hub.ratings()[0][a] == 3,
        what="the ratings kept",
    )
    assert hub.fits.wait_idle(60)


def test_notices_fade_errors_stay_and_a_refused_upload_shows_no_success_toast(
    page: Page, casl_app: CaslApp, tmp_path: Path, shot
):
    name = unique("Notices")
    open_profile(page, name)
    expect_text(page, re.compile(r"Runs: 0 "))
    notice = page.get_by_text("Profile created").first
    expect(notice).to_be_visible()
    expect(notice).to_be_hidden(timeout=20_000)  # a notice fades by itself
    open_folder(page, "Files", "Upload dataset")
    bad = tmp_path / "other.json"
    bad.write_text(
        json.dumps({"format": "casl.dataset/v1", "dt": 0.05, "demonstrations": [{"id": "a"}]})
    )
    page.locator("input[type=file]").set_input_files(bad)
    refused = page.get_by_text("Upload refused: nothing imported from other.json").first
    expect(refused).to_be_visible()
    toast = page.get_by_text(UPLOAD_TOAST)  # viser shows it before the server's verdict comes
    assert toast.count() == 0 or not toast.first.is_visible()
    shot(page, "upload-refused-no-toast")
    open_folder(page, "Files", "Load example runs")
    page.get_by_role("button", name="Load example runs").click()
    loaded = page.get_by_text("Example runs loaded").first
    expect(loaded).to_be_visible()
    expect(loaded).to_be_hidden(timeout=20_000)
    expect(refused).to_be_visible()  # the error outlived a notice that faded
