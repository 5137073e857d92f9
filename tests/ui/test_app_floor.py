"""The floor explains itself, checked in a browser at 1400 x 900 and kept as screenshots (pass
``--screenshots=DIR`` or set ``$CASL_SCREENSHOTS`` to keep them): the legend in view, unexplored
space hatched rather than red, the rating and the threshold shown as selected, replay progress,
and a runs table that does not wrap."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
from playwright.sync_api import Page, expect
from uihelpers import (
    choose,
    expect_text,
    load_examples,
    open_folder,
    open_profile,
    row,
    screen_point,
    session_of,
    unique,
    wait_for,
)

from app.scene import LEGEND
from app.server import CaslApp

pytestmark = pytest.mark.ui

SELECTED = 'span[data-selected="1"]'


@pytest.fixture
def wide(new_page) -> Page:
    return new_page(1400, 900)


def test_the_legend_is_in_view_with_the_floor(new_page, casl_app: CaslApp, shot):
    wide = new_page(1400, 900, dpr=1)  # the floor framed as at full resolution (uihelpers)
    name = unique("Legend")
    open_profile(wide, name)
    expect_text(wide, re.compile(r"Runs: 0 "))
    session = session_of(casl_app, name)
    assert len(session.scene.legend) == len(LEGEND)
    camera = session.client.camera
    framed = session.scene.camera_position
    wait_for(lambda: np.allclose(camera.position, framed, atol=0.1), what="the top-down camera")
    for node in session.scene.legend:  # on the floor's plane: in view whatever the panel shows
        x, y = screen_point(wide, session, tuple(node.position))
        assert 0 <= x <= 980 and 0 <= y <= 900  # left of the control panel, inside the window
    shot(wide, "legend-empty-floor")


def test_unexplored_space_is_hatched_grey_and_learned_unsafe_is_red(
    wide: Page, casl_app: CaslApp, shot
):
    name = unique("Hatch")
    open_profile(wide, name)
    load_examples(wide)
    session = session_of(casl_app, name)
    image = session.hub.view("paper").product.drawing.image
    hatch = np.all(image == (120, 120, 116), axis=-1)
    red = (image[..., 0] > 150) & (image[..., 1] < 90)
    assert 0.05 < hatch.mean() < 0.6  # the corners nobody drove through
    assert red.any()  # around the obstacle, where runs failed
    # far from every run: the corner of the floor is unexplored, not unsafe
    assert not red[:10, :10].any() and hatch[:10, :10].any()
    assert session.scene.has_node("/safety/heat")
    shot(wide, "floor-unexplored-vs-unsafe")


def test_the_rating_and_threshold_show_as_selected(wide: Page, casl_app: CaslApp, shot):
    name = unique("Chips")
    open_profile(wide, name)
    load_examples(wide)
    expect_text(wide, re.compile("not rated"))
    selected = wide.locator(SELECTED)
    expect(selected).to_have_count(1)  # only the threshold: 3, as the scale's words say
    expect(selected.first).to_have_text("3")
    row(wide, "Felt safety").get_by_role("button", name="4", exact=True).click()
    expect(selected).to_have_count(2)
    expect(selected.nth(0)).to_have_text("4")
    row(wide, "Too close for me below").get_by_role("button", name="none", exact=True).click()
    expect(selected.nth(1)).to_have_text("none")
    expect_text(wide, re.compile("nothing counts as too close"))
    shot(wide, "rating-selected")


@pytest.mark.parametrize(("width", "height"), [(1400, 900), (1024, 700)])
def test_the_runs_table_reads_without_wrapping_or_clipping(
    new_page, casl_app: CaslApp, shot, width: int, height: int
):
    wide = new_page(width, height)
    open_profile(wide, unique("Table"))
    load_examples(wide)
    table = wide.locator("table").first
    expect(table).to_be_visible()
    table.scroll_into_view_if_needed()
    heads = [h.strip() for h in table.locator("th").all_inner_texts()]
    assert heads == ["#", "result", "time", "clearance", "assist", "rated", "reward"]
    rows = table.locator("tr")
    heights = [rows.nth(i).bounding_box()["height"] for i in range(rows.count())]
    assert len(heights) == 13 and max(heights) < 1.5 * min(heights)  # one line per row
    cells = table.locator("th")
    boxes = [cells.nth(i).bounding_box() for i in range(cells.count())]
    for a, b in itertools.pairwise(boxes):
        assert b["x"] >= a["x"] + a["width"] - 0.5  # headers do not run together
    panel = table.locator("xpath=..").bounding_box()
    assert boxes[-1]["x"] + boxes[-1]["width"] <= panel["x"] + panel["width"] + 1
    assert boxes[-1]["x"] + boxes[-1]["width"] <= width  # inside the window
    shot(wide, f"runs-table-{width}x{height}")


def test_replay_shows_its_progress_in_its_own_folder(wide: Page, casl_app: CaslApp, shot):
    open_profile(wide, unique("Progress"))
    load_examples(wide)
    open_folder(wide, "Replay", "Replay run")
    choose(wide, "Replay run", "Run 4 (failed)")
    wide.get_by_role("button", name="Replay", exact=True).click()
    progress = wide.get_by_text(re.compile(r"^Replaying run 4: \d+\.\d / 2\.\d s"))
    expect(progress.first).to_be_visible()
    shot(wide, "replay-progress")
    expect_text(wide, re.compile(r"Replay of run 4 finished \(2\.\d s\)\."))


def test_at_1024_by_700_the_puck_and_the_legend_stay_clear_of_the_panel(new_page, casl_app, shot):
    narrow = new_page(1024, 700, dpr=1)  # framed as at full resolution
    name = unique("Narrow")
    open_profile(narrow, name)
    expect_text(narrow, re.compile(r"Runs: 0 "))
    session = session_of(casl_app, name)
    framed = session.scene.camera_position
    camera = session.client.camera
    wait_for(lambda: np.allclose(camera.position, framed, atol=0.1), what="the top-down camera")
    panel = narrow.get_by_text(re.compile(r"^Profile:")).first.bounding_box()
    puck = screen_point(narrow, session, tuple(session.scene.joystick.position))
    assert puck[0] + 60 < panel["x"]  # the whole puck (0.6 m) left of the panel
    for node in session.scene.legend:
        x, y = screen_point(narrow, session, tuple(node.position))
        assert 0 <= x < panel["x"] and 0 <= y <= 700
    # the light metre grid the Verify line's places ("x 1.20-1.50 y 2.30-2.60") are read on:
    # a line at every inner metre, numbered on the top and left edges, all in the window
    grid = session.scene.node("/world/grid")
    xs = {round(float(a[0]), 6) for a, b in grid.points if a[0] == b[0]}
    ys = {round(float(a[1]), 6) for a, b in grid.points if a[1] == b[1]}
    assert xs == set(range(1, 8)) and ys == set(range(1, 8))  # paper: 8 m by 8 m
    texts = {node.text for node in session.scene.grid_labels}
    assert {"x 0 m", "y m"} | {str(k) for k in range(1, 9)} <= texts
    for node in session.scene.grid_labels:
        x, y = screen_point(narrow, session, tuple(node.position))
        assert 12 <= x < panel["x"] and 12 <= y <= 700  # room for the text's own width
    shot(narrow, "narrow-1024x700")
