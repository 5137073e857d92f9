"""The drive panel's *Safety assist* readout (app/panels/drive.py), from the assist's state and
its last step, without a browser."""

from __future__ import annotations

import numpy as np
import pytest

from app.panels.drive import assist_readout
from app.tabstate import NO_SAFE_RUN, AssistInfo, TabState
from casl.drivers import scripted_dataset
from casl.filter import FilterResult, SafetyFilter
from casl.learner import fit
from casl.world import World

ON = AssistInfo(on=True, note="ready", ready=True, corrected=1, assisted=4, top_speed=0.95)


def step(asked, applied, *, active=False, feasible=True, h=0.5):
    return FilterResult(np.array(applied), np.array(asked), h, active, feasible, 0.0)


def test_the_readout_says_when_the_assist_corrects_and_by_how_much():
    text = assist_readout(ON, step([0.72, 0.0], [0.27, 0.16], active=True, h=0.63))
    assert text.startswith("Safety assist: **correcting** speed 0.72 → 0.27 m/s, turn 0.00 → 0.16")
    assert text.endswith("(h = 0.63) · corrected 25% of this run")


def test_where_no_input_is_safe_the_readout_says_so_and_what_it_applies():
    text = assist_readout(ON, step([0.72, 0.0], [-0.5, 1.5], active=True, feasible=False, h=-0.3))
    assert "**no safe input** here, least unsafe: speed 0.72 → -0.50 m/s" in text


def test_asked_for_more_than_its_top_speed_the_readout_says_the_assist_holds_it_there():
    text = assist_readout(ON, step([1.2, 0.0], [0.95, 0.0], h=2.0))
    assert "at its top speed 0.95 m/s" in text
    # accelerating toward the asked speed is no hold at the top speed
    assert "top speed" not in assist_readout(ON, step([1.2, 0.0], [0.5, 0.0]))
    assert "not correcting (h = 0.50)" in assist_readout(ON, step([0.5, 0.0], [0.5, 0.0]))


def test_off_and_waiting_say_so():
    off = AssistInfo(on=False, note="", ready=False, corrected=0, assisted=0)
    assert assist_readout(off, None) == "Safety assist: off"
    waiting = AssistInfo(on=True, note="no model yet", ready=False, corrected=0, assisted=0)
    assert assist_readout(waiting, None) == "Safety assist: on, waiting (no model yet)"


def test_a_tab_driven_flat_out_with_the_assist_is_held_at_its_top_speed_and_told_so():
    world = World.load("paper")
    model = fit(scripted_dataset(world, n_runs=12, seed=0)).model
    state = TabState()
    state.change_world(world)
    state.set_start(4)  # start 5: the goal straight ahead
    state.speed_fraction = 1.0  # asks for 1.2 m/s
    state.set_filter(SafetyFilter(model, state.config.dynamics()), "ready")
    state.set_assist(True)
    assert state.start_run() is None
    readouts, fastest = set(), 0.0
    while (report := state.step((1.0, 0.0), trail=False)) is not None and report.ended is None:
        fastest = max(fastest, float(state.sim.velocity[0]))
        readouts.add(assist_readout(state.assist_info(), report.filter_result).split(" (h")[0])
    top = state.assist_info().top_speed
    assert top is not None and fastest == pytest.approx(top, abs=1e-9)
    held = f"Safety assist: on, at its top speed {top:.2f} m/s, the fastest the chair can stop"
    assert held + " from within what it reads ahead" in readouts


def test_with_no_run_that_ended_well_in_the_fit_the_readout_says_the_assist_will_hold_the_chair():
    info = AssistInfo(on=True, note=NO_SAFE_RUN, ready=True, corrected=3, assisted=3)
    held = assist_readout(info, step([0.5, 0.0], [0.0, 0.0], active=True, feasible=False, h=-0.4))
    assert held.startswith("Safety assist: **no safe input** here")
    assert held.endswith("· corrected 100% of this run · " + NO_SAFE_RUN)
    assert assist_readout(ON, None) == "Safety assist: on · corrected 25% of this run"  # ready
