"""app.tabstate: every transition of a tab's mode, the run a world change or logout hands back,
and the I/O thread storing while the user changes world (no viser, no browser)."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from app.readout import held
from app.tabstate import TRANSITIONS, IllegalTransition, Mode, TabState
from casl.core.barrier import BarrierPoints
from casl.core.dynamics import Unicycle
from casl.core.model import SafetyModel
from casl.data.world import World
from casl.filter import FilterConfig, SafetyFilter, way_out

PAPER = World.load("paper")
DOORWAY = World.load("doorway")


@pytest.fixture
def state() -> TabState:
    s = TabState()
    assert s.change_world(PAPER) is None
    return s


def recording(state: TabState, ticks: int = 20) -> TabState:
    assert state.start_run() is None
    for _ in range(ticks):
        state.step((1.0, 0.0), trail=False)
    return state


@pytest.mark.parametrize(("start", "to"), list(itertools.product(Mode, Mode)))
def test_only_the_listed_transitions_are_allowed(start: Mode, to: Mode):
    s = TabState()
    s._mode = start  # the table itself is under test
    with s.lock:
        if to in TRANSITIONS[start]:
            s._go(to)
            assert s._mode is to
        else:
            with pytest.raises(IllegalTransition):
                s._go(to)
            assert s._mode is start


def test_a_tab_starts_at_login_and_a_world_makes_it_idle():
    s = TabState()
    assert s.mode is Mode.LOGIN
    assert s.start_run() == "open a world first"
    s.change_world(PAPER)
    assert s.mode is Mode.IDLE


def test_a_run_records_then_is_stored(state: TabState):
    recording(state)
    assert state.mode is Mode.RECORDING
    assert "being recorded" in (state.start_run() or "")
    ended = state.stop_run()
    assert ended is not None and ended.reason == "stopped" and ended.world is PAPER
    assert state.mode is Mode.SAVING
    assert "still being stored" in (state.start_run() or "")
    assert state.stop_run() is None and not state.discard_run()
    assert state.saved() and state.mode is Mode.IDLE
    assert state.start_run() is None


def test_discard_goes_back_to_idle_and_keeps_nothing(state: TabState):
    recording(state)
    assert state.discard_run() and state.mode is Mode.IDLE
    assert not state.discard_run()


def test_a_world_change_while_recording_hands_the_run_back_and_leaves_the_tab_saving(
    state: TabState,
):
    recording(state)
    ended = state.change_world(DOORWAY)
    assert ended is not None and ended.world is PAPER and ended.steps == 20
    assert state.world is DOORWAY and state.mode is Mode.SAVING
    assert state.saved() and state.mode is Mode.IDLE
    assert state.start_run() is None  # the controls are usable again


def test_a_world_change_while_saving_does_not_let_a_new_run_start(state: TabState):
    recording(state)
    assert state.stop_run() is not None
    assert state.change_world(DOORWAY) is None  # the old code wrote "idle" over "saving" here
    assert state.mode is Mode.SAVING
    assert state.start_run() is not None
    assert state.saved() and state.start_run() is None


def test_logout_while_recording_hands_the_run_back_and_a_late_save_leaves_login_alone(
    state: TabState,
):
    recording(state)
    ended = state.logout()
    assert ended is not None and state.mode is Mode.LOGIN and state.world is None
    assert not state.saved() and state.mode is Mode.LOGIN


def test_close_while_recording_discards_and_is_final(state: TabState):
    recording(state)
    assert state.close() is True
    assert state.mode is Mode.CLOSED
    assert state.change_world(PAPER) is None and state.logout() is None and not state.saved()
    assert state.start_run() is not None and state.step((1.0, 0.0), trail=False) is None
    assert state.close() is False


def test_a_run_ending_in_the_tick_goes_to_saving_once(state: TabState):
    state.set_start(0)  # start 1 of the paper world faces the obstacle
    assert state.start_run() is None
    ends = []
    for _ in range(3000):
        report = state.step((1.0, 0.0), trail=False)
        if report is None:
            break
        if report.ended is not None:
            ends.append(report)
    assert len(ends) == 1 and ends[0].halo == "crash" and ends[0].ended.sim.outcome == "collision"
    assert state.mode is Mode.SAVING


def test_the_run_clock_starts_at_the_first_command(state: TabState):
    assert state.start_run() is None
    for _ in range(50):  # a second standing still at the start
        report = state.step((0.0, 0.0), trail=False)
        assert report is not None and report.waiting
    assert state.sim is not None and state.sim.t == 0.0
    state.step((1.0, 0.0), trail=False)
    assert state.sim.t == pytest.approx(0.02)
    report = state.step((0.0, 0.0), trail=False)  # once moving, standing still is part of the run
    assert report is not None and not report.waiting and state.sim.t == pytest.approx(0.04)


def test_replay_reports_progress_and_ends_idle(state: TabState):
    states = np.zeros((11, 3))
    assert state.start_replay(states, 0.02, 4) is None and state.mode is Mode.REPLAY
    times = []
    for _ in range(20):
        report = state.step((0.0, 0.0), trail=False)
        if report is None:
            break
        times.append((report.t, report.duration, report.replay_finished))
    assert times[0] == (0.0, pytest.approx(0.2), False)
    assert times[-1][2] and state.mode is Mode.IDLE
    assert state.start_run() is None
    assert state.start_replay(states, 0.02, 4) == "finish the run being recorded first"


def race(seed: int) -> tuple[TabState, list[object], list[object], list[BaseException]]:
    """A user thread (start, stop, change world at random) against an I/O thread that keeps
    finishing saves; returns the state, the simulators of the runs started, the runs handed
    back and any exception raised."""
    s = TabState()
    s.change_world(PAPER)
    ended: list[object] = []
    errors: list[BaseException] = []
    rng = np.random.default_rng(seed)
    started: list[object] = []  # the simulator of each run that started

    def user() -> None:
        try:
            for i in range(60):
                choice = rng.integers(4)
                if choice == 0:
                    if s.start_run() is None:
                        started.append(s.sim)
                    s.step((1.0, 0.0), trail=False)
                    continue
                got = s.stop_run() if choice == 1 else s.change_world(DOORWAY if i % 2 else PAPER)
                if got is not None:
                    ended.append(got)
        except BaseException as exc:
            errors.append(exc)

    def io() -> None:
        try:
            for _ in range(400):
                s.saved()
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=user), threading.Thread(target=io)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    return s, started, ended, errors


@pytest.mark.parametrize("seed", range(20))
def test_storing_on_the_io_thread_while_the_user_changes_world_leaves_a_usable_tab(seed: int):
    """Whatever the interleaving: no transition is illegal, each ended run is handed back once,
    and the tab ends idle with its controls usable."""
    s, started, ended, errors = race(seed)
    assert not errors
    last = s.stop_run()  # the run still being recorded, if any
    ended = ended + ([last] if last is not None else [])
    assert started  # the race did record runs
    assert [e.sim for e in ended] == started  # type: ignore[attr-defined]
    s.saved()
    assert s.mode is Mode.IDLE and s.start_run() is None


def test_closing_while_a_run_is_stored_keeps_the_store_going_and_the_tab_closed(state: TabState):
    recording(state)
    ended = state.stop_run()
    assert ended is not None
    assert state.close() is False  # nothing discarded: the run is being stored
    assert not state.saved() and state.mode is Mode.CLOSED


def test_the_mode_is_read_under_the_lock(state: TabState):
    """Another thread (the fit's, the I/O thread's) reading the mode waits for a transition in
    progress instead of seeing a half-made change (the old mode string was read unlocked)."""
    seen: list[Mode] = []
    lock = _WatchedLock()
    state.lock = lock  # type: ignore[assignment]
    with lock:
        reader = threading.Thread(target=lambda: seen.append(state.mode))
        reader.start()
        assert lock.waiting.wait(10)  # the reader asked for the lock while it was held
        assert not seen
        state._go(Mode.RECORDING)  # a transition, as start_run makes it
    reader.join(10)
    assert seen == [Mode.RECORDING]


class _WatchedLock:
    """A lock that says when another thread starts waiting for it (no timed guess)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.waiting = threading.Event()

    def __enter__(self) -> None:
        if not self._lock.acquire(blocking=False):
            self.waiting.set()
            self._lock.acquire()

    def __exit__(self, *exc: object) -> None:
        self._lock.release()


def test_a_tick_report_made_before_a_transition_is_stale(state: TabState):
    """The tick draws its readouts after it let go of the lock; a discard in between must win
    (a late 'Recording: 4.0 s' once overwrote 'Run discarded: nothing stored.')."""
    recording(state)
    report = state.step((1.0, 0.0), trail=True)
    assert report is not None and report.generation == state.generation
    assert state.discard_run()
    assert report.generation != state.generation


def wall_ahead_of_start_1(
    distance: float, *, steer: bool = True, margins: bool = False
) -> SafetyFilter:
    """A filter whose h falls across a wall ``distance`` ahead of paper's start 1, square to its
    heading (centres along the wall), rising to 1 elsewhere; ``steer``:
    ``FilterConfig.steer_when_held``; ``margins``: the model marked as a margins model's floor,
    whose assist creeps on below its level (``FilterConfig.creep_speed``)."""
    start = PAPER.starts[0]
    ahead = np.array([np.cos(start.heading), np.sin(start.heading)])
    across = np.array([-ahead[1], ahead[0]])
    centres = (
        np.array([start.x, start.y]) + distance * ahead + np.outer(np.arange(-2, 2.01, 0.2), across)
    )
    model = SafetyModel(
        sigma=0.3,
        centers=centres,
        theta=np.full(len(centres), -1.3),
        bias=1.0,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(Unicycle(), 8),
        info={"margins": {"world": PAPER.name}} if margins else {},
    )
    return SafetyFilter(model, config=FilterConfig(steer_when_held=steer))


def test_a_held_chair_gets_the_filters_way_out_on_the_ticks_whose_readout_is_drawn(state: TabState):
    # the chair at the start is just below the assist's level; the assist only holds it
    f = wall_ahead_of_start_1(1.2, steer=False)
    state.set_filter(f, "ready")
    state.set_assist(True)
    assert state.start_run() is None
    quiet = state.step((1.0, 0.0), trail=False)  # no readout drawn for this tick: not looked for
    assert quiet.executed.way_out is None and held(quiet.executed.asked, quiet.executed.result)
    drawn = state.step((1.0, 0.0), trail=True)
    executed = drawn.executed
    assert held(executed.asked, executed.result)  # Forward cut to (almost) nothing
    out = way_out(f, drawn.pose, speed=executed.asked[0])
    assert out is not None and out.move in ("left", "right")  # a wall square ahead: turn
    assert executed.way_out == out.words == f"turn {out.move} to get out"
    turning = state.step((0.0, 1.0), trail=True)  # turning on the spot is let through: no hold
    assert not turning.executed.result.active and turning.executed.way_out is None


def test_held_straight_ahead_the_assist_turns_the_chair_and_no_way_out_is_looked_for(
    state: TabState,
):
    f = wall_ahead_of_start_1(1.2)  # FilterConfig.steer_when_held, the default
    state.set_filter(f, "ready")
    state.set_assist(True)
    assert state.start_run() is None
    executed = state.step((1.0, 0.0), trail=True).executed
    assert executed.result.steered in ("left", "right")
    assert executed.way_out is None  # the readout says the turn itself
    assert abs(executed.done[1]) > 0.0 and executed.done[0] <= 0.1 * executed.asked[0]


def test_a_chair_the_assist_does_not_hold_gets_no_way_out(state: TabState):
    state.set_filter(wall_ahead_of_start_1(3.0), "ready")  # the wall far ahead
    state.set_assist(True)
    assert state.start_run() is None
    report = state.step((1.0, 0.0), trail=True)
    assert not held(report.executed.asked, report.executed.result)
    assert report.executed.way_out is None


def test_below_a_margins_assists_level_the_chair_creeps_on_and_no_way_out_is_looked_for(
    state: TabState,
):
    """Where the assist lets the chair on at a creep (a margins model), the readout gets the
    creep speed and the chair is not taken for held: it moves, and no way out is searched."""
    f = wall_ahead_of_start_1(1.3, steer=False, margins=True)
    assert f.creep_speed == FilterConfig().creep_speed
    state.set_filter(f, "ready")
    state.set_assist(True)
    assert state.assist_info().creep_speed == f.creep_speed
    assert state.start_run() is None
    steps = [state.step((1.0, 0.0), trail=True).executed for _ in range(25)]
    below = [s for s in steps if s.result.h < f.level]
    assert len(below) > 10  # it drove on below the level, toward the wall
    for s in below:
        assert s.result.active and s.way_out is None
        assert 0.03 < s.done[0] <= f.creep_speed + 1e-4  # the rows allow HOLD_SLACK / |c0| more
    state.set_filter(wall_ahead_of_start_1(1.2), "ready")
    assert state.assist_info().creep_speed is None  # a positional model's assist holds
