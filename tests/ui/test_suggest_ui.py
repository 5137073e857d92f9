"""Suggestions in the browser: *Suggest next run* shows a ghost chair and its target, *Start from
here* puts the chair there, the *Uncertainty* layer switches on, and a compare answer in the Rank
panel changes the ranking and refits."""

from __future__ import annotations

import re

import numpy as np
import pytest
from playwright.sync_api import Page, expect
from uihelpers import (
    choose,
    field,
    load_examples,
    open_folder,
    open_profile,
    row,
    session_of,
    unique,
    wait_for,
)

from app.server import CaslApp
from app.session import Session
from app.tabstate import Mode

pytestmark = pytest.mark.ui


def suggested(page: Page, app: CaslApp, prefix: str) -> Session:
    name = unique(prefix)
    open_profile(page, name)
    load_examples(page)
    page.get_by_role("button", name="Suggest next run").click()
    session = session_of(app, name)
    wait_for(
        lambda: all(session.scene.has_node(p) for p in ("/suggestion/chair", "/suggestion/target")),
        what="the ghost chair and its target",  # drawn one after the other
    )
    return session


def test_the_ghost_chair_appears_at_the_suggestion_and_start_from_here_puts_the_chair_there(
    page: Page, casl_app: CaslApp, shot
):
    session = suggested(page, casl_app, "Ghost")
    shown = session.screen.suggest.shown
    assert shown is not None and shown.kind == "drive"
    product = session.hub.view("paper").product
    assert shown == next(s for s in product.suggestions if s.kind == "drive")  # the fit's own
    ghost = session.scene.node("/suggestion/chair")
    np.testing.assert_allclose(ghost.position[:2], (shown.start.x, shown.start.y), atol=1e-6)
    ring = session.scene.node("/suggestion/target").points[:, 0, :2]
    np.testing.assert_allclose(
        np.hypot(*(ring - shown.target.center).T), shown.target.radius, atol=1e-3
    )
    reason = page.get_by_text(re.compile(r"Start at the ghost chair .* drive through the ring"))
    expect(reason.first).to_be_visible()  # plain words; the library's reason in the tooltip
    assert re.search(r"\(\d\.\d, \d\.\d\)", reason.first.get_attribute("title") or "")
    assert not re.search(r"\(\d\.\d, \d\.\d\)|score", reason.first.inner_text())
    shot(page, "suggest-ghost-chair")
    assert session.scene.node("/safety/uncertainty").visible is False  # off at first
    open_folder(page, "Layers", "Uncertainty")
    field(page, "Uncertainty").check()
    wait_for(lambda: session.scene.node("/safety/uncertainty").visible, what="the layer on")
    shot(page, "suggest-uncertainty-layer")

    pose = (shown.start.x, shown.start.y, shown.start.heading)
    page.get_by_role("button", name="Start from here").click()
    wait_for(
        lambda: (
            session.scene._pose is not None and np.allclose(session.scene._pose, pose, atol=1e-3)
        ),
        what="the chair on the ghost",
    )
    assert session.state.start_pose() == pose
    # it says what it did, and the Start pose box shows it (it read "1" before)
    expect(page.get_by_text(re.compile(r"The chair is on the ghost chair")).first).to_be_visible()
    expect(field(page, "Start pose")).to_have_value("ghost chair")
    first = session.world.starts[0]
    choose(page, "Start pose", "1")  # back to the world's start 1, and to the ghost again
    wait_for(
        lambda: session.state.start_pose() == (first.x, first.y, first.heading), what="start 1"
    )
    expect(field(page, "Start pose")).to_have_value("1")
    choose(page, "Start pose", "ghost chair")
    wait_for(lambda: session.state.start_pose() == pose, what="the ghost chair's start again")
    page.get_by_role("button", name="Start run").click()
    wait_for(lambda: session.state.is_(Mode.RECORDING), what="recording")
    np.testing.assert_allclose(session.state.sim.state, pose, atol=1e-9)
    page.get_by_role("button", name="Discard run").click()
    wait_for(lambda: session.state.is_(Mode.IDLE), what="the run discarded")


def test_a_compare_answer_changes_the_ranking_and_refits(page: Page, casl_app: CaslApp, shot):
    name = unique("Compare")
    open_profile(page, name)
    load_examples(page)
    session = session_of(casl_app, name)
    hub, world = session.hub, session.world
    successful = [r.id for r in hub.view("paper").runs if not r.failed]
    for run_id in successful:  # every run "3": the order among them is open
        hub.rate(world, run_id, 3)
    wait_for(
        lambda: (
            hub.fits.wait_idle(1.0) and hub.store.dataset("paper").successes[0].rank is not None
        ),
        timeout=30,
        what="the fit of the ratings",
    )
    wait_for(lambda: session.screen.rank.question is not None, what="a compare question")
    expect(row(page, "Which felt safer?")).to_be_visible()
    a, b = session.screen.rank.question
    fits = hub.view("paper").n_fits
    assert hub.store.ranking().kind == "ratings"
    shot(page, "compare-question")
    row(page, "Which felt safer?").get_by_role("button", name="A", exact=True).click()

    def a_above_b() -> bool:
        ranking = hub.store.ranking()
        where = {i: g for g, group in enumerate(ranking.order) for i in group}
        return ranking.kind == "ratings" and where.get(a, -1) > where.get(b, 99)

    wait_for(a_above_b, what="A ranked above B")  # within their rating: both stay 3
    assert hub.store.ranking_history()[-1].kind == "ratings" and hub.ratings()[0][a] == 3
    wait_for(lambda: hub.view("paper").n_fits > fits, timeout=30, what="the refit")
    dataset = hub.store.dataset("paper")
    reward = {d.id: d.reward for d in dataset.demonstrations}
    names = {r.id: r.run.name for r in hub.view("paper").runs}
    assert reward[names[a]] > reward[names[b]]
    assert hub.fits.wait_idle(30)  # no refit still drawing for this tab once it closes
