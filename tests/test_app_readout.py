"""app.readout: the *Safety assist* readout's wording, from the assist's state and the step the
chair executed (pure: no tab, no browser)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.readout import (
    HELD_SHARE,
    KEEP_FORWARD,
    NO_SAFE_RUN,
    NO_WAY_OUT,
    RECENT_CUT,
    TOLERANCE,
    AssistInfo,
    ExecutedStep,
    assist_readout,
    held,
    way_out_words,
)
from casl.filter import FilterResult, WayOut
from casl.filter.way_out import WORDS

ON = AssistInfo(
    on=True,
    note="ready",
    ready=True,
    corrected=1,
    assisted=4,
    top_speed=0.95,
    level=0.4,
    recording=True,
)


def step(asked, done, *, active=False, feasible=True, h=0.5, since_cut=None, ended=None, out=None):
    """An executed step whose filter turned ``asked`` into ``done`` (the chair applied ``done``)."""
    result = FilterResult(np.array(done), np.array(asked), h, active, feasible, 0.0)
    return ExecutedStep(
        tuple(asked), tuple(done), result, since_cut=since_cut, ended=ended, way_out=out
    )


def test_a_cut_says_what_was_asked_what_was_done_and_why():
    text = assist_readout(ON, step([0.72, 0.0], [0.27, 0.16], active=True, h=0.63))
    assert text == (
        "Safety assist: **correcting** · asked speed 0.72 m/s, turn 0.00 rad/s; done 0.27 m/s, "
        "0.16 rad/s · as asked, the chair would get closer than your runs say is safe (h = 0.63; "
        "the assist keeps h at 0.40 or more) · corrected 25% of this run"
    )


def test_a_cut_below_the_level_says_the_chair_is_already_too_close():
    text = assist_readout(ON, step([0.5, 0.0], [0.0, 0.3], active=True, h=0.21))
    assert "**correcting**" in text and "done 0.00 m/s, 0.30 rad/s" in text
    assert "closer than your runs say is safe (h = 0.21, under the assist's level 0.40)" in text


def test_where_no_input_is_safe_the_readout_says_so_and_what_it_does():
    text = assist_readout(ON, step([0.72, 0.0], [-0.5, 1.5], active=True, feasible=False, h=-0.3))
    assert text.startswith(
        "Safety assist: **no safe input** here · asked speed 0.72 m/s, turn 0.00 rad/s; "
        "done -0.50 m/s, 1.50 rad/s · every input takes the chair closer"
    )


def test_a_chair_still_behind_the_command_just_after_a_cut_is_still_being_corrected():
    """The filter leaves this step's (acceleration-bounded) command alone, but the chair is slow
    because of the cut a moment ago: that is no "not correcting"."""
    recent = assist_readout(ON, step([0.57, 0.0], [0.03, 0.0], since_cut=0.1))
    assert recent.startswith("Safety assist: **correcting** · asked speed 0.57 m/s")
    assert "getting back up to what you ask after the assist cut it" in recent
    long_ago = assist_readout(ON, step([0.57, 0.0], [0.03, 0.0], since_cut=RECENT_CUT + 1))
    assert "correct" not in long_ago.replace("corrected 25%", "")
    assert "the chair is getting up to what you ask" in long_ago


@given(
    asked=st.tuples(st.floats(-1.2, 1.2), st.floats(-2.0, 2.0)),
    done=st.tuples(st.floats(-1.2, 1.2), st.floats(-2.0, 2.0)),
    active=st.booleans(),
    feasible=st.booleans(),
    since_cut=st.none() | st.floats(0.0, 5.0),
)
def test_not_correcting_is_said_only_when_the_chair_does_what_was_asked(
    asked, done, active, feasible, since_cut
):
    text = assist_readout(
        ON, step(asked, done, active=active, feasible=feasible, since_cut=since_cut)
    )
    if "not correcting" in text:
        assert not active
        assert abs(asked[0] - done[0]) <= TOLERANCE and abs(asked[1] - done[1]) <= TOLERANCE
    if active:
        assert "**correcting**" in text or "**no safe input**" in text
    assert f"asked speed {asked[0]:.2f} m/s, turn {asked[1]:.2f} rad/s" in text
    assert f"done {done[0]:.2f} m/s, {done[1]:.2f} rad/s" in text


def test_doing_what_was_asked_is_not_correcting():
    assert assist_readout(ON, step([0.5, 0.0], [0.5, 0.0])) == (
        "Safety assist: on, not correcting · asked speed 0.50 m/s, turn 0.00 rad/s; done 0.50 "
        "m/s, 0.00 rad/s (h = 0.50) · corrected 25% of this run"
    )
    slowing = assist_readout(ON, step([0.0, 0.0], [0.4, 0.0]))
    assert "the chair is slowing to what you ask" in slowing and "not correcting" not in slowing


def test_asked_for_more_than_its_top_speed_the_readout_says_the_assist_holds_it_there():
    text = assist_readout(ON, step([1.2, 0.0], [0.95, 0.0], h=2.0))
    assert text.startswith(
        "Safety assist: on, at its top speed 0.95 m/s, the fastest the chair can stop from "
        "within what it reads ahead · asked speed 1.20 m/s"
    )
    # accelerating toward the asked speed is no hold at the top speed
    assert "top speed" not in assist_readout(ON, step([1.2, 0.0], [0.5, 0.0]))


@pytest.mark.parametrize("outcome", ["goal", "collision", "timeout"])
@pytest.mark.parametrize(("active", "feasible"), [(True, True), (True, False), (False, True)])
def test_once_the_run_has_ended_nothing_is_said_about_correcting(outcome, active, feasible):
    last = step([0.5, 0.0], [0.0, 0.0], active=active, feasible=feasible, ended=outcome)
    assert assist_readout(ON, last) == "Safety assist: on"
    after = AssistInfo(on=True, note="ready", ready=True, corrected=0, assisted=0, level=0.4)
    assert assist_readout(after, None) == "Safety assist: on"


def test_the_share_corrected_is_only_of_a_run_being_recorded():
    """A world change or a new run starts from no run: the last run's share is not carried."""
    idle = AssistInfo(on=True, note="ready", ready=True, corrected=3, assisted=12, recording=False)
    assert assist_readout(idle, None) == "Safety assist: on"
    assert assist_readout(ON, None) == "Safety assist: on"  # a new run, no step yet


def test_off_and_waiting_say_so():
    off = AssistInfo(on=False, note="", ready=False, corrected=0, assisted=0)
    assert assist_readout(off, step([0.5, 0.0], [0.5, 0.0])) == "Safety assist: off"
    waiting = AssistInfo(on=True, note="no model yet", ready=False, corrected=0, assisted=0)
    assert assist_readout(waiting, None) == "Safety assist: on, waiting (no model yet)"


def test_with_no_run_that_ended_well_in_the_fit_the_readout_says_what_the_assist_lets_through():
    info = AssistInfo(
        on=True, note=NO_SAFE_RUN, ready=True, corrected=3, assisted=3, level=0.4, recording=True
    )
    held = assist_readout(info, step([0.5, 0.0], [0.0, 0.0], active=True, feasible=False, h=-0.4))
    assert held.startswith("Safety assist: **no safe input** here")
    assert held.endswith("· corrected 100% of this run · " + NO_SAFE_RUN)
    # what the hold rule does (casl.FilterConfig below_level="hold"), not "will hold the chair"
    assert "turn on the spot" in NO_SAFE_RUN and "switch the assist off" in NO_SAFE_RUN
    assert "will hold" not in NO_SAFE_RUN


def test_a_way_out_named_by_the_assist_is_shown_with_the_cut():
    text = assist_readout(ON, step([0.5, 0.0], [0.0, 0.0], active=True, out="turn left to get out"))
    assert "· **turn left to get out** · corrected 25% of this run" in text


def test_a_turn_the_assist_makes_toward_the_way_out_is_said_as_such():
    """``FilterResult.steered``: asked straight ahead and held, the assist turned the chair on the
    spot; the readout says it turns, and which way, not that it holds the chair."""
    r = FilterResult(np.array([0.0, 0.75]), np.array([0.72, 0.0]), 0.35, True, True, 0.0, "left")
    executed = ExecutedStep(asked=(0.72, 0.0), done=(0.0, 0.75), result=r)
    text = assist_readout(ON, executed)
    assert text.startswith("Safety assist: **turning left to get out** · ")
    assert "done 0.00 m/s, 0.75 rad/s" in text and "turns left on the spot" in text
    assert "not correcting" not in text


def result_of(asked, u, *, active=True, feasible=True) -> FilterResult:
    return FilterResult(
        np.array(u, dtype=float), np.array(asked, dtype=float), 0.1, active, feasible, 0.0
    )


@pytest.mark.parametrize(
    ("asked", "u", "active", "feasible", "expected"),
    [
        ((0.72, 0.0), (0.0, 0.0), True, True, True),  # Forward cut to nothing
        ((0.72, 0.0), (HELD_SHARE * 0.72, 0.3), True, True, True),  # to a quarter
        ((0.72, 0.0), (0.5, 0.4), True, True, False),  # steered round at speed: no hold
        ((0.72, 0.0), (0.72, 0.0), False, True, False),  # let through
        ((0.0, 1.0), (0.0, 0.0), True, True, True),  # asked only to turn, turn cut
        ((0.0, 0.0), (0.0, 0.0), True, True, False),  # asked nothing: nothing held
        ((0.5, 0.0), (0.0, 1.0), True, False, True),  # no safe input, the chair stopped
        ((0.72, 0.0), (0.51, -0.3), True, False, False),  # too fast to brake in a step: slowed
    ],
)
def test_the_chair_is_held_when_the_cut_leaves_at_most_a_quarter_of_what_was_asked(
    asked, u, active, feasible, expected
):
    assert held(asked, result_of(asked, u, active=active, feasible=feasible)) is expected
    assert held(asked, None) is False  # the assist off: nothing holds the chair


def test_the_way_out_in_words_is_the_filters_or_else_switching_the_assist_off():
    out = WayOut("right", WORDS["right"], -0.6, (0.5, 0.0))
    assert way_out_words(out) == "turn right to get out"
    assert way_out_words(out, (0.72, 0.0)) == "turn right to get out"
    forward = WayOut("forward", WORDS["forward"], 0.0, (0.5, 0.0))
    assert way_out_words(forward, (0.0, 0.0)) == "drive forward to get out"
    # already asking forward, held only while its own turn dies away: no "drive forward"
    assert way_out_words(forward, (0.72, 0.0)) == KEEP_FORWARD == "keep driving forward to get out"
    assert way_out_words(None) == NO_WAY_OUT
    assert "switch Safety assist off" in NO_WAY_OUT
    text = assist_readout(ON, step([0.5, 0.0], [0.0, 0.0], active=True, out=way_out_words(None)))
    assert text.startswith("Safety assist: **correcting**")
    assert f"· **{NO_WAY_OUT}** · corrected 25% of this run" in text


CREEPING = dataclasses.replace(ON, creep_speed=0.3)  # a margins model's assist


def test_below_a_margins_assists_level_the_readout_says_the_chair_is_let_on_slowly():
    """A margins model's assist lets the chair on below its level (casl.FilterConfig
    .creep_speed): the readout says that, not "only what takes it no closer"."""
    text = assist_readout(CREEPING, step([0.72, 0.0], [0.12, 0.0], active=True, h=0.11))
    assert "**correcting**" in text and "done 0.12 m/s, 0.00 rad/s" in text
    assert (
        "the chair is getting closer than you like to be (h = 0.11, under the assist's level "
        "0.40): it lets the chair on slowly, at most 0.30 m/s toward what is near" in text
    )
    assert "no closer" not in text
    in_red = assist_readout(CREEPING, step([0.72, 0.0], [0.0, 0.3], active=True, h=-0.2))
    assert "it lets through only what takes it no closer" in in_red  # no creep in the red


def test_a_chair_let_on_at_a_creep_is_not_held_and_one_stopped_still_is():
    asked = (0.72, 0.0)
    creeping = result_of(asked, [0.08, 0.0])
    assert held(asked, creeping)  # under a quarter of the asked speed: held, without a creep
    assert not held(asked, creeping, creep_speed=0.3)
    assert held(asked, result_of(asked, [0.02, 0.0]), creep_speed=0.3)
