"""The way out in plain words (casl.filter.way_out): the move the assist lets through."""

import math

import numpy as np
import pytest

from casl.core.barrier import BarrierPoints
from casl.core.dynamics import SingleIntegrator, Unicycle
from casl.core.model import SafetyModel
from casl.filter import SafetyFilter, WayOut, way_out

UNICYCLE = Unicycle()


def wall_model(x_wall: float) -> SafetyModel:
    """h falls to -1 across a wall at x = x_wall (centres along it), rising to 1 elsewhere."""
    ys = np.arange(-3.0, 3.01, 0.2)
    return SafetyModel(
        sigma=0.3,
        centers=np.column_stack([np.full(len(ys), x_wall), ys]),
        theta=np.full(len(ys), -1.3),
        bias=1.0,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )


def test_facing_a_wall_the_way_out_is_the_nearer_turn_away_from_it():
    f = SafetyFilter(wall_model(0.9))
    for heading, move in ((0.3, "left"), (-0.3, "right"), (0.0, "left")):  # a tie: left
        x = np.array([0.3, 0.0, heading])
        assert f.filter(x, [0.5, 0.0]).active  # forward is cut
        out = f.way_out(x)
        assert isinstance(out, WayOut) and out.move == move
        assert out.words == f"turn {move} to get out"
        assert (out.turn > 0) == (move == "left") and abs(out.turn) < math.pi
        turned = np.array([x[0], x[1], x[2] + out.turn])
        assert not f.filter(turned, out.u).active  # after the turn, forward passes
        assert not f.filter(x, [0.0, math.copysign(1.0, out.turn)]).active  # and the turn does


def test_with_nothing_ahead_the_way_out_is_forward():
    f = SafetyFilter(wall_model(-5.0))
    out = way_out(f, [0.0, 0.0, 0.0])
    assert out is not None and out.move == "forward" and out.turn == 0.0
    assert out.words == "drive forward to get out"


def test_boxed_in_ahead_on_every_heading_the_way_out_is_backing_up():
    """A dip in h all round the chair's front ring but not under its own rim or behind it: no
    heading lets it drive forward, reversing passes."""
    ring = 0.62 * np.column_stack(
        [
            np.cos(np.linspace(0, 2 * np.pi, 40, endpoint=False)),
            np.sin(np.linspace(0, 2 * np.pi, 40, endpoint=False)),
        ]
    )
    model = SafetyModel(
        sigma=0.12,
        centers=ring,
        theta=np.full(len(ring), -2.0),
        bias=1.0,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )
    f = SafetyFilter(model)
    out = f.way_out([0.0, 0.0, 0.0])
    assert out is None or out.move == "reverse"


def test_a_robot_that_does_not_turn_has_no_way_out_to_name():
    model = SafetyModel(
        sigma=0.4, centers=[[0.0, 0.0]], theta=[1.0], bias=0.5, dynamics="single_integrator"
    )
    assert way_out(SafetyFilter(model, SingleIntegrator()), [0.0, 0.0]) is None


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.0])
def test_the_way_out_never_names_a_move_the_assist_cuts(heading):
    f = SafetyFilter(wall_model(0.9))
    x = np.array([0.2, 0.1, heading])
    out = f.way_out(x)
    assert out is not None
    turned = np.array([x[0], x[1], x[2] + out.turn])
    result = f.filter(turned, out.u)
    assert result.feasible and not result.active
