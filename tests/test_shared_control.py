"""The shared-control figures of an assisted run."""

from __future__ import annotations

import pytest

from casl.assessment.shared_control import SharedControlTally


def test_an_unchanged_run_agrees_fully_and_was_never_corrected():
    tally = SharedControlTally()
    for _ in range(10):
        tally.add([1.0, 0.2], [1.0, 0.2], corrected=False)
    f = tally.figures()
    assert (f.steps, f.corrected_share, f.agreement, f.mean_correction) == (10, 0.0, 1.0, 0.0)


def test_agreement_is_one_minus_the_angle_over_pi():
    tally = SharedControlTally()
    tally.add([1.0, 0.0], [0.0, 1.0], corrected=True)  # a right angle: 0.5
    tally.add([1.0, 0.0], [-1.0, 0.0], corrected=True)  # the opposite: 0
    f = tally.figures()
    assert f.agreement == pytest.approx(0.25) and f.corrected_share == 1.0
    assert f.mean_correction == pytest.approx((2**0.5 + 2.0) / 2)


def test_a_stop_for_a_command_counts_as_a_right_angle_and_no_command_is_left_out():
    tally = SharedControlTally()
    tally.add([1.0, 0.0], [0.0, 0.0], corrected=True)
    tally.add([0.0, 0.0], [0.0, 0.0], corrected=False)  # nothing asked: no agreement to score
    f = tally.figures()
    assert f.agreement == pytest.approx(0.5) and f.corrected_share == 0.5


def test_tallies_merge_as_one():
    a, b, both = SharedControlTally(), SharedControlTally(), SharedControlTally()
    for t in (a, both):
        t.add([1.0, 0.0], [0.5, 0.5], corrected=True)
    for t in (b, both):
        t.add([0.3, -1.0], [0.3, -1.0], corrected=False)
    a.merge(b)
    assert a.figures() == both.figures()
