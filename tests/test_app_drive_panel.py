"""The drive panel's *Safety assist* readout as a tab drives (app/tabstate.py, app/readout.py):
computed from the step the chair executed, reset on a new run and a world change; no browser."""

from __future__ import annotations

import numpy as np
import pytest

from app.readout import TOLERANCE, assist_readout
from app.tabstate import TabState
from casl.data.world import World
from casl.filter import SafetyFilter
from casl.learner import fit
from casl.simulation.drivers import scripted_dataset

PAPER = World.load("paper")


@pytest.fixture(scope="module")
def paper_model():
    return fit(scripted_dataset(PAPER, n_runs=12, seed=0)).model


def assisted_tab(model, start: int, speed_fraction: float = 0.6) -> TabState:
    state = TabState()
    state.change_world(PAPER)
    state.set_start(start)
    state.speed_fraction = speed_fraction
    state.set_filter(SafetyFilter(model, state.config.dynamics()), "ready")
    state.set_assist(True)
    assert state.start_run() is None
    return state


def drive(state: TabState, command, max_ticks: int = 3000):
    """Tick the tab with ``command`` until its run ends; each report with its readout."""
    out = []
    for _ in range(max_ticks):
        report = state.step(command, trail=False)
        if report is None:
            break
        out.append((report, assist_readout(state.assist_info(), report.executed)))
        if report.ended is not None:
            break
    return out


def test_a_tab_driven_flat_out_with_the_assist_is_held_at_its_top_speed_and_told_so(paper_model):
    state = assisted_tab(paper_model, 4, speed_fraction=1.0)  # start 5: the goal ahead; 1.2 m/s
    readouts = [text for report, text in drive(state, (1.0, 0.0)) if report.ended is None]
    top = state.assist_info().top_speed
    fastest = float(np.max(state.sim.trajectory()[1][:, 0]))
    assert top is not None and fastest == pytest.approx(top, abs=1e-9)
    held = f"Safety assist: on, at its top speed {top:.2f} m/s, the fastest the chair can stop"
    assert any(t.startswith(held + " from within what it reads ahead · asked") for t in readouts)


def test_the_readout_is_the_step_the_chair_executed_and_never_not_correcting_while_cut(
    paper_model,
):
    """Start 1 faces the round obstacle: the assist cuts Forward; every readout names what the
    simulator applied in that step, and none says "not correcting" while that differs from
    what was asked."""
    state = assisted_tab(paper_model, 0)
    reports = drive(state, (1.0, 0.0), max_ticks=1500)
    applied = state.sim.trajectory()[1]
    cut = 0
    for i, (report, text) in enumerate(reports):
        step = report.executed
        assert step is not None and step.done == pytest.approx(tuple(applied[i]), abs=0)
        assert f"done {step.done[0]:.2f} m/s, {step.done[1]:.2f} rad/s" in text or report.ended
        differs = max(abs(a - d) for a, d in zip(step.asked, step.done, strict=True)) > TOLERANCE
        if differs:
            assert "not correcting" not in text
        cut += step.result is not None and step.result.active
    assert cut > 20  # the assist did cut the command
    assert any("**correcting**" in text for _, text in reports)


def test_the_readout_resets_on_a_new_run_and_on_a_world_change(paper_model):
    state = assisted_tab(paper_model, 0)
    drive(state, (1.0, 0.0), max_ticks=200)  # toward the obstacle: corrected a while
    info = state.assist_info()
    assert info.recording and info.corrected > 0
    state.stop_run()
    state.saved()
    assert state.start_run() is None  # a new run: no share, no step yet
    fresh = state.assist_info()
    assert (fresh.corrected, fresh.assisted) == (0, 0)
    assert assist_readout(fresh, None) == "Safety assist: on"
    drive(state, (1.0, 0.0), max_ticks=200)
    state.stop_run()
    state.saved()
    state.change_world(World.load("doorway"))  # a world change: nothing of the last run
    moved = state.assist_info()
    assert (moved.corrected, moved.assisted, moved.recording) == (0, 0, False)
    state.set_filter(SafetyFilter(paper_model, state.config.dynamics()), "ready")
    assert assist_readout(state.assist_info(), None) == "Safety assist: on"


def test_the_step_that_reaches_the_goal_says_nothing_about_correcting(paper_model):
    state = assisted_tab(paper_model, 4)  # start 5: the goal straight ahead
    reports = drive(state, (1.0, 0.0))
    last, text = reports[-1]
    assert last.ended is not None and last.ended.reason == "goal" and last.halo == "goal"
    assert text == "Safety assist: on"
