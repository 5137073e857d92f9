"""The *Verify* layer in a browser: after the example runs are fitted, violated, unknown and
false-safe floor is drawn over the heat map with the summary in words, and the layer switch hides
it. The session's server, set to a coarse grid, so the verification takes seconds."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect
from uihelpers import (
    expect_text,
    load_examples,
    open_folder,
    open_profile,
    session_of,
    unique,
    wait_for,
)

from casl.assessment.verification import VerifyConfig

pytestmark = pytest.mark.ui


def test_verify_layer_draws_the_floor_and_says_the_summary(new_page, casl_app, monkeypatch, shot):
    # the session's server with a coarse grid, rather than a server (and two processes) of its own
    monkeypatch.setattr(
        casl_app.verifier, "config", VerifyConfig(cell=0.2, min_cell=0.2, headings=4)
    )
    app = casl_app
    page = new_page(1400, 900, url=app.url)
    name = unique("Verify")
    open_profile(page, name)
    load_examples(page)
    session = session_of(app, name)
    wait_for(lambda: session.scene.has_node("/safety/heat"), timeout=120, what="the heat map")
    open_folder(page, "Layers", "Verify")
    expect_text(page, "turn the layer on to check the model shown")
    assert not session.scene.has_node("/safety/verify")  # nothing runs while it is off
    box = page.get_by_role("checkbox", name="Verify")
    box.check()
    wait_for(lambda: session.scene.has_node("/safety/verify"), timeout=120, what="the layer")
    expect_text(page, re.compile(r"Verify \(\d+ s\): certified [\d.]+ %"), timeout=30_000)
    expect_text(page, re.compile(r"false-safe area [\d.]+ m\^2"))
    assert len(session.scene.legend) > 0  # the floor's legend names the Verify colours
    shot(page, "verify-layer")
    box.uncheck()
    node = session.scene._nodes["/safety/verify"]
    wait_for(lambda: not node.visible, what="the layer hidden")
    expect(box).not_to_be_checked()
