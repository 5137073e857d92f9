"""app.runs: storing a run that ended, and what the tab is told; here, a run that the time limit
ended (no browser: the tab's state, a real store, the fit service in its thread)."""

from __future__ import annotations

import pytest

from app.fitting import FitService
from app.panels.rank import RankPanel, choice_label, outcome_of
from app.profiles import ProfileHub
from app.runs import StoredVerdict, store_run
from app.tabstate import Mode, TabState
from casl.data.world import World
from casl.storage import Store

PAPER = World.load("paper")


class Sink:
    def __init__(self) -> None:
        self.verdicts: list[StoredVerdict] = []

    def run_stored(self, verdict: StoredVerdict) -> None:
        self.verdicts.append(verdict)


@pytest.fixture
def hub(tmp_path):
    store = Store(tmp_path / "casl.db")
    store.create_profile("tess")
    service = FitService(debounce=0.05, processes=False)
    yield ProfileHub(store.open_profile("tess"), service)
    service.close()
    store.close()


def held_until_the_limit(limit: float = 1.0):
    """A tab whose chair turns on the spot (never reaching the goal or a wall) until the limit."""
    state = TabState(time_limit=limit)
    state.change_world(PAPER)
    assert state.start_run() is None
    reports = []
    while (report := state.step((0.0, 1.0), trail=False)) is not None:
        reports.append(report)
        if report.ended is not None:
            break
    return state, reports


def test_a_run_the_time_limit_ends_is_timed_out_not_a_goal():
    state, reports = held_until_the_limit()
    last = reports[-1]
    assert last.ended is not None and last.ended.reason == "timeout"
    assert last.ended.sim.outcome == "timeout" and last.halo == "timeout"  # not the goal's ring
    assert [r.ended is not None for r in reports].count(True) == 1 and state.mode is Mode.SAVING


def test_a_timed_out_run_is_stored_as_such_and_kept_out_of_the_fit_until_rated(hub):
    _, reports = held_until_the_limit()
    ended = reports[-1].ended
    assert ended is not None
    sink = Sink()
    store_run(sink, ended, hub, None)
    (verdict,) = sink.verdicts
    assert verdict.error is None and verdict.rateable
    assert verdict.text == (
        "Run 1 stored: timed out after 1.0 s. Not in the fit unless you rate it under **Rank**."
    )
    (run,) = hub.store.runs("paper")
    assert run.outcome == "timeout" and not run.failed
    assert hub.store.dataset("paper").demonstrations == []
    (view,) = hub.view("paper").runs
    assert view.label == "unused" and outcome_of(view) == "timed out"
    assert choice_label(view, None) == "Run 1 (1.0 s, timed out, not rated)"
    status = RankPanel.status_line(hub.view("paper"))
    assert status.startswith("Runs: 1 (0 failed, 0 successful, 1 timed out, not in the fit)")
    hub.rate(PAPER, run.id, 4)
    (rated,) = hub.store.dataset("paper").demonstrations
    assert rated.id == run.name and rated.outcome == "timeout" and rated.label == "safe"
    assert hub.fits.wait_idle(60)
