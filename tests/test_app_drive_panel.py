"""The drive panel's *Safety assist* readout (app/panels/drive.py), from the assist's state and
its last step, without a browser."""

from __future__ import annotations

import numpy as np

from app.panels.drive import assist_readout
from app.tabstate import AssistInfo
from casl.filter import FilterResult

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
