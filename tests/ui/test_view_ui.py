"""``casl view`` in a browser: the arm scenario's 3-D model, its runs and blame, the h = 0
surface, and the Level slider redrawing it."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import Browser, expect
from uihelpers import TIMEOUT_MS, row

import casl
from app.view import ModelView

pytestmark = pytest.mark.ui


@pytest.fixture(scope="module")
def arm_files(tmp_path_factory) -> tuple[str, str]:
    folder = tmp_path_factory.mktemp("view")
    data = casl.arm_dataset(seed=0)
    data.save(folder / "d.json")
    casl.fit(data).model.save(folder / "m.json")
    return str(folder / "m.json"), str(folder / "d.json")


def test_view_draws_the_surface_and_the_level_slider_redraws_it(browser: Browser, arm_files, shot):
    view = ModelView(*arm_files, host="127.0.0.1", port=0)
    context = browser.new_context(viewport={"width": 1280, "height": 860})
    context.set_default_timeout(TIMEOUT_MS)
    try:
        page = context.new_page()
        page.goto(view.url)
        body = page.locator("body")
        expect(body).to_contain_text(
            re.compile(r"\d+ blamed \(red\), \d+ exonerated"), timeout=TIMEOUT_MS
        )
        expect(body).to_contain_text(
            re.compile(r"Surface h = 0\.000: [\d,]+ triangles"), timeout=TIMEOUT_MS
        )
        expect(page.locator("canvas").first).to_be_visible()
        level = row(page, "Level").get_by_role("textbox")
        level.fill("0.8")
        level.press("Enter")
        expect(body).to_contain_text(
            re.compile(r"Surface h = 0\.800: [\d,]+ triangles"), timeout=TIMEOUT_MS
        )
        assert float(view.gui_level.value) == pytest.approx(0.8)
        shot(page, "casl-view")
    finally:
        context.close()
        view.close()
