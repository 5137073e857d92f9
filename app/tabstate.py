"""The state of one tab, without viser: its mode, world, chair, the run being recorded, the replay.

A :class:`TabState` is what the 50 Hz tick, viser's callback threads and the app's I/O thread
share. Every change of :class:`Mode` goes through :meth:`TabState._go`, under ``self.lock``, and
only along :data:`TRANSITIONS`; a refused change raises :class:`IllegalTransition` (a bug, never
a user error). The public methods are the user's and the threads' actions; each takes the lock
once, changes what it changes and returns what the caller must do next (a run to store, a
reason the action was refused), so that nothing is drawn, stored or notified with the lock held.

::

    LOGIN --open world--> IDLE --start_run--> RECORDING --tick: goal/collision/timeout--> SAVING
      ^                   |  ^                  |  | stop_run (stored)                     |
      |                   |  +--discard_run-----+  +-------------------------------------->|
      |                   +--start_replay--> REPLAY --stop_replay / end--> IDLE            |
      +------------ logout (from any mode but CLOSED) <-- ... -- saved() --> IDLE <--------+
    any mode --close--> CLOSED (final)

A world change, a profile switch (logout) or a tab close while a run is recorded ends that run:
:meth:`change_world` and :meth:`logout` hand it back to be stored as ``stopped`` (the mode goes
to SAVING, or LOGIN), :meth:`close` discards it. While a run is being stored (SAVING) a world
change keeps SAVING, so no new run starts before the last one is in the database; the I/O thread
calls :meth:`saved` when it is.
"""

from __future__ import annotations

import enum
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.readout import ASSIST_READY, NO_SAFE_RUN, AssistInfo, ExecutedStep, held, way_out_words
from casl.assessment.shared_control import SharedControlFigures, SharedControlTally
from casl.data.world import Pose, World
from casl.filter import SafetyFilter, WayOut, way_out
from casl.simulation.sim import Simulator, StepResult, WheelchairConfig

DT = 0.02  # [s] simulation step: 50 Hz
RUN_TIME_LIMIT = 180.0  # [s] of simulated time; the run ends as "timeout"
TURN_FRACTION = 0.8  # of the chair's fastest turn, at full deflection


class Mode(enum.Enum):
    LOGIN = "login"  # no profile open
    IDLE = "idle"  # a world is open, nothing recorded or replayed
    RECORDING = "recording"  # a run is being driven and recorded
    SAVING = "saving"  # a run ended and the I/O thread is storing it
    REPLAY = "replay"  # a stored run is played back
    CLOSED = "closed"  # the tab is gone (final)


TRANSITIONS: dict[Mode, frozenset[Mode]] = {
    Mode.LOGIN: frozenset({Mode.IDLE, Mode.CLOSED}),
    Mode.IDLE: frozenset({Mode.IDLE, Mode.RECORDING, Mode.REPLAY, Mode.LOGIN, Mode.CLOSED}),
    Mode.RECORDING: frozenset({Mode.SAVING, Mode.IDLE, Mode.LOGIN, Mode.CLOSED}),
    Mode.SAVING: frozenset({Mode.SAVING, Mode.IDLE, Mode.LOGIN, Mode.CLOSED}),
    Mode.REPLAY: frozenset({Mode.IDLE, Mode.RECORDING, Mode.LOGIN, Mode.CLOSED}),
    Mode.CLOSED: frozenset(),
}


class IllegalTransition(RuntimeError):
    """A mode change not in :data:`TRANSITIONS` (a bug in the caller)."""


@dataclass(frozen=True)
class EndedRun:
    """A run that ended, as it was when it ended (the tab may change world or close before the
    I/O thread stores it). ``reason``: how it ended, the simulator's outcome (``goal``,
    ``collision``, ``timeout``) or ``stopped`` (by the person, a world change, a logout)."""

    sim: Simulator
    reason: str
    world: World
    assist_steps: int
    corrected_steps: int
    steps: int
    start_index: int
    moved: bool = True  # False: no command came, the run is empty
    shared: SharedControlFigures | None = None  # the assisted steps' figures, if any


@dataclass(frozen=True)
class StepPlan:
    """A chair's step, planned by :meth:`TabState.begin_step`: ``u`` is the input to apply (the
    assist's, if it is on), ``asked`` the person's; the tab's lock is held until it is
    finished (:meth:`TabState.finish_step`) or abandoned."""

    sim: Simulator
    u: np.ndarray
    asked: np.ndarray
    result: Any  # the assist's FilterResult, or None
    halo: str
    trail: bool


@dataclass(frozen=True)
class TickReport:
    """What one tick did, for the session to draw (no field is drawn by the state itself)."""

    mode: Mode
    pose: np.ndarray | None = None
    halo: str = "idle"  # idle, assist, correcting, crash, goal, timeout, replay
    trail: np.ndarray | None = None
    ended: EndedRun | None = None
    filter_result: Any = None
    executed: ExecutedStep | None = None  # the step the chair executed, for the assist readout
    t: float = 0.0  # [s] of the run, or of the replay
    duration: float = 0.0  # [s] of the replayed run
    clearance: float = 0.0
    waiting: bool = False  # recording, but no command yet: the clock has not started
    replay_finished: bool = False
    number: int = 0  # of the replayed run
    generation: int = 0  # of the state when the tick made this report


class TabState:
    """The state of one tab (see the module docstring). Thread-safe."""

    def __init__(
        self,
        config: WheelchairConfig | None = None,
        *,
        dt: float = DT,
        time_limit: float = RUN_TIME_LIMIT,
    ):
        self.lock = threading.Lock()
        # Held (briefly, never with ``lock``) by whoever draws the run's live readouts and trail:
        # the tick draws a report only if no transition came since (``generation``), and a user
        # action draws its verdict after its transition, so a late tick cannot overwrite it.
        self.view_lock = threading.RLock()
        self._generation = 0
        self.config = config or WheelchairConfig()
        self.dt = dt
        self.time_limit = time_limit
        self._mode = Mode.LOGIN
        self.world: World | None = None
        self.sim: Simulator | None = None
        self.start_index = 0
        self._start_here: Pose | None = None  # a suggested start, instead of the world's
        self._suggested: Pose | None = None  # the suggested start last chosen in this world
        self.speed_fraction = 0.6
        self._assist = False
        self._filter: SafetyFilter | None = None
        self._filter_note = "no model yet"
        self._reset_counts()
        self._replay: np.ndarray | None = None
        self._replay_index = 0.0
        self._replay_step = 1.0
        self._replay_dt = DT
        self.replay_number = 0

    # -- the mode -------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        with self.lock:
            return self._mode

    @property
    def generation(self) -> int:
        """How many transitions there have been (a report of an older generation is stale)."""
        with self.lock:
            return self._generation

    def _go(self, to: Mode) -> None:
        """The one place the mode changes (call with ``self.lock`` held)."""
        if to not in TRANSITIONS[self._mode]:
            raise IllegalTransition(f"{self._mode.name} -> {to.name} is not a transition of a tab")
        self._mode = to
        self._generation += 1

    def _reset_counts(self) -> None:
        """A new run, or no run: nothing driven, nothing corrected (call with the lock held)."""
        self._steps = self._assist_steps = self._corrected_steps = 0
        self._shared = SharedControlTally()
        self._moved = False
        self._last_filter: Any = None
        self._last_cut: float | None = None  # [s] run time of the assist's last cut

    def _end_run(self, reason: str) -> EndedRun:
        assert self.sim is not None and self.world is not None
        shared = self._shared.figures() if self._shared.steps else None
        ended = EndedRun(
            self.sim,
            reason,
            self.world,
            self._assist_steps,
            self._corrected_steps,
            self._steps,
            self.start_index,
            self._moved,
            shared,
        )
        self._go(Mode.SAVING)
        return ended

    # -- worlds and profiles --------------------------------------------------------------

    def change_world(self, world: World) -> EndedRun | None:
        """Open ``world`` (also the first world after login). A run being recorded ends and is
        returned, to be stored as ``stopped``; a replay stops; a run being stored stays SAVING."""
        with self.lock:
            if self._mode is Mode.CLOSED:
                return None
            ended = self._end_run("stopped") if self._mode is Mode.RECORDING else None
            self.world = world
            self.start_index = 0
            self._start_here = self._suggested = None
            self.sim = Simulator(world, self.config, dt=self.dt, time_limit=self.time_limit)
            self._filter = None
            self._filter_note = "no model yet"
            self._replay = None
            self._reset_counts()  # the ended run keeps its own counts
            self._go(Mode.SAVING if self._mode is Mode.SAVING else Mode.IDLE)
            return ended

    def logout(self) -> EndedRun | None:
        """Back to the login screen; a run being recorded is returned to be stored."""
        with self.lock:
            if self._mode is Mode.CLOSED:
                return None
            ended = self._end_run("stopped") if self._mode is Mode.RECORDING else None
            self._replay = None
            self._reset_counts()
            self._go(Mode.LOGIN)
            self.world = None
            return ended

    def close(self) -> bool:
        """The tab is gone; returns whether a run being recorded was discarded."""
        with self.lock:
            if self._mode is Mode.CLOSED:
                return False
            discarded = self._mode is Mode.RECORDING and self._moved
            self._replay = None
            self._go(Mode.CLOSED)
            return discarded

    def set_start(self, index: int) -> bool:
        """Choose start pose ``index``; returns whether the chair should be put there now."""
        with self.lock:
            if self.world is None or not 0 <= index < len(self.world.starts):
                return False
            self.start_index = index
            self._start_here = None
            return self._mode is Mode.IDLE

    def start_here(self, pose: Pose) -> bool:
        """Start the next runs from ``pose`` (a suggested start) until another start pose or world
        is chosen; returns whether the chair should be put there now."""
        with self.lock:
            if self.world is None:
                return False
            self._start_here = self._suggested = pose
            return self._mode is Mode.IDLE

    def start_choice(self) -> tuple[int | None, Pose | None]:
        """What the *Start pose* box shows: the world start's index, or None for the suggested
        start; and the suggested start last chosen in this world, to choose again (or None)."""
        with self.lock:
            return (None if self._start_here is not None else self.start_index), self._suggested

    def start_pose(self) -> tuple[float, float, float] | None:
        with self.lock:
            if self.world is None:
                return None
            start = (
                self._start_here
                if self._start_here is not None
                else self.world.starts[self.start_index]
            )
            return start.x, start.y, start.heading

    # -- runs -----------------------------------------------------------------------------

    def start_run(self) -> str | None:
        """Start recording from the chosen start; returns why not, or None."""
        with self.lock:
            if self.world is None or self._mode in (Mode.LOGIN, Mode.CLOSED):
                return "open a world first"
            if self._mode is Mode.RECORDING:
                return "a run is being recorded: stop or discard it first"
            if self._mode is Mode.SAVING:
                return "the last run is still being stored; try again in a moment"
            sim = Simulator(self.world, self.config, dt=self.dt, time_limit=self.time_limit)
            sim.reset(self._start_here if self._start_here is not None else self.start_index)
            self.sim = sim
            self._replay = None
            self._reset_counts()
            self._go(Mode.RECORDING)
            return None

    def stop_run(self) -> EndedRun | None:
        """End the run now (to be stored as ``stopped``); None if none is recorded."""
        with self.lock:
            if self._mode is not Mode.RECORDING:
                return None
            return self._end_run("stopped")

    def discard_run(self) -> bool:
        with self.lock:
            if self._mode is not Mode.RECORDING:
                return False
            self._go(Mode.IDLE)
            return True

    def saved(self) -> bool:
        """The I/O thread stored (or failed to store) the run; returns whether the tab is idle
        again because of it (False if it had moved on: logged out, closed)."""
        with self.lock:
            if self._mode is not Mode.SAVING:
                return False
            self._go(Mode.IDLE)
            return True

    # -- the assist -----------------------------------------------------------------------

    def set_filter(self, new_filter: SafetyFilter | None, note: str) -> None:
        with self.lock:
            self._filter = new_filter
            self._filter_note = note

    def set_assist(self, on: bool) -> None:
        with self.lock:
            self._assist = bool(on)

    def assist_info(self) -> AssistInfo:
        with self.lock:
            return AssistInfo(
                self._assist,
                self._filter_note,
                self._filter is not None,
                self._corrected_steps,
                self._assist_steps,
                self._filter.top_speed if self._filter is not None else None,
                self._filter.level if self._filter is not None else None,
                self._mode is Mode.RECORDING,
                self._filter.creep_speed if self._filter is not None else None,
            )

    # -- replay ---------------------------------------------------------------------------

    def start_replay(self, states: np.ndarray, dt: float, number: int) -> str | None:
        with self.lock:
            if self._mode in (Mode.RECORDING, Mode.SAVING):
                return "finish the run being recorded first"
            if self._mode not in (Mode.IDLE, Mode.REPLAY):
                return "open a world first"
            self._replay = np.asarray(states)
            self._replay_index = 0.0
            self._replay_step = self.dt / dt
            self._replay_dt = dt
            self.replay_number = number
            if self._mode is Mode.REPLAY:
                return None
            self._go(Mode.REPLAY)
            return None

    def stop_replay(self) -> bool:
        with self.lock:
            if self._mode is not Mode.REPLAY:
                return False
            self._replay = None
            self._go(Mode.IDLE)
            return True

    # -- the tick -------------------------------------------------------------------------

    def step(self, command: tuple[float, float], *, trail: bool) -> TickReport | None:
        """One tick: step the chair by ``command`` (speed, turn in [-1, 1]) or the replay.
        ``trail``: also return the path so far. None when there is nothing to step."""
        begun = self.begin_step(command, trail=trail, blocking=True)
        if isinstance(begun, StepPlan):
            try:
                step = begun.sim.step(begun.u)
            except BaseException:
                self.abandon(begun)
                raise
            return self.finish_step(begun, step)
        return begun

    def begin_step(
        self, command: tuple[float, float], *, trail: bool, blocking: bool = False
    ) -> StepPlan | TickReport | None:
        """The first half of a tick, for a tick that steps many tabs' chairs in one pass
        (:func:`casl.simulation.sim.step_many`): the input to apply (the assist's, if it is on) as a
        :class:`StepPlan`, which holds the lock until :meth:`finish_step` or :meth:`abandon`;
        or the report of a tick that needs no step (a replay, a chair waiting for its first
        command); or None: nothing to step, or (``blocking=False``) the lock is held by another
        thread right now, so this tab skips this tick rather than make every other tab wait
        (a simulated run's clock is its steps, so a skipped tick delays nothing of the run)."""
        if not self.lock.acquire(blocking=blocking):
            return None
        keep = False
        try:
            if self._mode is Mode.RECORDING and self.sim is not None:
                begun = self._plan(self.sim, command, trail)
                keep = isinstance(begun, StepPlan)
                return begun
            if self._mode is Mode.REPLAY and self._replay is not None:
                return self._play(self._replay, trail)
            return None
        finally:
            if not keep:
                self.lock.release()

    def abandon(self, plan: StepPlan) -> None:
        """Give up a planned step (its chair did not move): let go of the lock."""
        self.lock.release()

    def _plan(
        self, sim: Simulator, command: tuple[float, float], trail: bool
    ) -> StepPlan | TickReport:
        speed, turn = command
        if not self._moved and speed == 0.0 and turn == 0.0:
            # the clock starts at the first command: standing still at the start is no part of it
            return TickReport(
                Mode.RECORDING,
                pose=sim.state,
                waiting=True,
                clearance=sim.clearance,
                generation=self._generation,
            )
        self._moved = True
        cfg = self.config
        v = speed * self.speed_fraction * (cfg.v_max if speed >= 0 else -cfg.v_min)
        w = turn * TURN_FRACTION * (cfg.omega_max if turn >= 0 else -cfg.omega_min)
        u = asked = np.array([v, w])
        halo, result = "idle", None
        if self._assist and self._filter is not None:
            lo, hi = sim.input_bounds()
            result = self._filter.filter(sim.state, u, u_min=lo, u_max=hi)
            self._shared.add(np.minimum(np.maximum(u, lo), hi), result.u, corrected=result.active)
            u = result.u
            self._assist_steps += 1
            self._corrected_steps += bool(result.active)
            self._last_filter = result
            halo = "correcting" if result.active else "assist"
        return StepPlan(sim, u, asked, result, halo, trail)

    def finish_step(self, plan: StepPlan, step: StepResult) -> TickReport:
        """The second half of a tick: record ``step`` (the chair's step under ``plan.u``), end
        the run if it ended, and let go of the lock :meth:`begin_step` took."""
        try:
            return self._finish(plan, step)
        finally:
            self.lock.release()

    def _finish(self, plan: StepPlan, step: StepResult) -> TickReport:
        sim, result, halo = plan.sim, plan.result, plan.halo
        self._steps += 1
        if result is not None and result.active:
            self._last_cut = step.t
        asked_u = (float(plan.asked[0]), float(plan.asked[1]))
        out = None
        steered = result is not None and result.steered is not None  # the readout names it
        if (
            plan.trail
            and self._filter is not None
            and held(asked_u, result, self._filter.creep_speed)
            and not steered
        ):
            # from where the step left the chair; looked for only on the ticks whose readout is
            # drawn (5 Hz): it takes up to a few dozen filter steps (under a millisecond)
            out = way_out_words(self._way_out(self._filter, step.state, asked_u[0]), asked_u)
        executed = ExecutedStep(
            asked=asked_u,
            done=(float(step.u_applied[0]), float(step.u_applied[1])),
            result=result,
            since_cut=None if self._last_cut is None else step.t - self._last_cut,
            ended=sim.outcome,
            way_out=out,
        )
        ended = None
        if step.done:
            assert sim.outcome is not None
            ended = self._end_run(sim.outcome)  # goal, collision or timeout
            halo = {"collision": "crash", "goal": "goal"}.get(sim.outcome, "timeout")
        # a view: the tick thread, the only one that steps the chair, draws it before the next step
        path = sim.path() if plan.trail or ended is not None else None
        return TickReport(
            Mode.RECORDING,
            pose=step.state,
            halo=halo,
            trail=path,
            ended=ended,
            filter_result=self._last_filter if self._assist else None,
            executed=executed,
            t=sim.t,
            clearance=sim.clearance,
            generation=self._generation,
        )

    @staticmethod
    def _way_out(f: SafetyFilter, x: np.ndarray, asked_speed: float) -> WayOut | None:
        """The filter's way out from ``x`` (:func:`casl.filter.way_out`): forward at the speed
        the person asked (within the assist's top speed), else at the filter's default."""
        speed = min(asked_speed, float(f.u_max[0])) if asked_speed > 0.0 else None
        return way_out(f, x, speed=speed)

    def _play(self, states: np.ndarray, trail: bool) -> TickReport:
        index = int(self._replay_index)
        duration = (len(states) - 1) * self._replay_dt
        if index >= len(states):
            self._replay = None
            self._go(Mode.IDLE)
            return TickReport(
                Mode.REPLAY,
                pose=states[-1],
                halo="replay",
                trail=states,
                t=duration,
                duration=duration,
                replay_finished=True,
                number=self.replay_number,
                generation=self._generation,
            )
        self._replay_index += self._replay_step
        return TickReport(
            Mode.REPLAY,
            pose=states[index],
            halo="replay",
            trail=states[: index + 1] if trail else None,
            t=index * self._replay_dt,
            duration=duration,
            number=self.replay_number,
            generation=self._generation,
        )

    # -- for the panels -------------------------------------------------------------------

    def is_(self, *modes: Mode) -> bool:
        with self.lock:
            return self._mode in modes

    def under_lock(self, read: Callable[[TabState], Any]) -> Any:
        """``read(self)`` with the lock held (for tests that look at several fields at once)."""
        with self.lock:
            return read(self)


__all__ = [
    "ASSIST_READY",
    "DT",
    "NO_SAFE_RUN",
    "RUN_TIME_LIMIT",
    "TRANSITIONS",
    "AssistInfo",
    "EndedRun",
    "IllegalTransition",
    "Mode",
    "StepPlan",
    "TabState",
    "TickReport",
]
