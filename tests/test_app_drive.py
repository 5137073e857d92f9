"""app.drive: latched directions, releases, the joystick and the dead-man timeout."""

from __future__ import annotations

import pytest

from app.drive import DriveInput


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def drive(clock: Clock) -> DriveInput:
    return DriveInput(timeout=0.5, key_timeout=0.7, clock=clock)


def test_no_input_is_standstill(drive):
    assert drive.command() == (0.0, 0.0)
    assert not drive.active


def test_a_held_button_drives_until_the_dead_man_timeout(drive, clock):
    drive.hold("forward")
    assert drive.command() == (1.0, 0.0)
    clock.t += 0.49
    assert drive.command() == (1.0, 0.0)
    clock.t += 0.02
    assert drive.command() == (0.0, 0.0)


def test_repeated_holds_keep_driving(drive, clock):
    for _ in range(20):  # a hold callback every 50 ms for a second
        drive.hold("forward")
        clock.t += 0.05
        assert drive.command() == (1.0, 0.0)


def test_release_stops_at_once(drive):
    drive.hold("forward", "left")
    drive.release("forward")
    assert drive.command() == (0.0, 1.0)
    drive.release("left")
    assert drive.command() == (0.0, 0.0)


def test_keys_latch_longer_to_cover_the_auto_repeat_delay(drive, clock):
    drive.key("forward")
    clock.t += 0.6  # longer than the button timeout, shorter than the first auto-repeat
    assert drive.command() == (1.0, 0.0)
    clock.t += 0.11
    assert drive.command() == (0.0, 0.0)


def test_a_tap_of_a_turn_key_turns_a_few_degrees(drive, clock):
    drive.key("left")
    assert drive.command() == (0.0, 1.0)
    clock.t += 0.16  # the old 0.7 s latch turned the chair about 50-60 degrees per tap
    assert drive.command() == (0.0, 0.0)


def test_a_tap_turns_the_chair_by_a_few_degrees_in_the_simulator(clock):
    import numpy as np

    from app.tabstate import TURN_FRACTION
    from casl.data.world import World
    from casl.simulation.sim import Simulator, WheelchairConfig

    drive = DriveInput(clock=clock)
    cfg = WheelchairConfig()
    sim = Simulator(World.load("paper"), cfg, dt=0.02)
    sim.reset(0)
    h0 = sim.state[2]
    drive.key("left")
    for _ in range(100):  # 2 s
        clock.t += 0.02
        _, turn = drive.command()
        sim.step([0.0, turn * TURN_FRACTION * cfg.omega_max])
    assert 2.0 < np.degrees(sim.state[2] - h0) < 12.0


def test_a_held_turn_key_keeps_turning_once_the_repeats_come(drive, clock):
    drive.key("right")
    clock.t += 0.5  # the keyboard's repeat delay: the tap's latch has run out meanwhile
    drive.key("right")
    for _ in range(30):  # auto-repeat at 30 Hz for a second
        assert drive.command() == (0.0, -1.0)
        clock.t += 1 / 30
        drive.key("right")
    clock.t += 0.21  # the repeats stop (key released, or the window lost focus): dead-man
    assert drive.command() == (0.0, 0.0)


def test_a_held_forward_key_stops_soon_after_the_repeats_stop(drive, clock):
    drive.key("forward")
    for _ in range(40):
        clock.t += 0.05
        drive.key("forward")
    assert drive.command() == (1.0, 0.0)
    clock.t += 0.21  # no key state outlives the repeats by more than repeat_timeout
    assert drive.command() == (0.0, 0.0)


def test_a_diagonal_key_drives_and_turns(drive):
    drive.key("forward", "right")
    assert drive.command() == (1.0, -1.0)


def test_opposite_directions_cancel(drive):
    drive.hold("forward", "reverse", "left", "right")
    assert drive.command() == (0.0, 0.0)


def test_joystick_overrides_latches_and_is_clipped(drive, clock):
    drive.hold("reverse")
    drive.joystick(2.0, -0.3)
    assert drive.command() == (1.0, -0.3)
    drive.joystick_end()
    assert drive.command() == (-1.0, 0.0)  # the button is still latched
    drive.joystick(0.5, 0.5)
    clock.t += 0.51
    assert drive.command() == (0.0, 0.0)


def test_joystick_ignores_non_finite_values(drive):
    drive.joystick(float("nan"), 0.0)
    assert drive.command() == (0.0, 0.0)


def test_stop_drops_everything(drive):
    drive.hold("forward")
    drive.key("left")
    drive.joystick(1.0, 1.0)
    drive.stop()
    assert drive.command() == (0.0, 0.0)


def test_unknown_direction_is_refused(drive):
    with pytest.raises(ValueError):
        drive.hold("up")  # type: ignore[arg-type]


def test_seconds_since_input(drive, clock):
    drive.key("forward")
    clock.t += 2.0
    assert drive.seconds_since_input() == pytest.approx(2.0)
