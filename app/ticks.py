"""The 50 Hz tick over every tab (:func:`run_tick`), and what one tick of a tab looks like on
screen (:func:`show_tick`): the chair's pose and ring, the trail, and the 5 Hz readouts
(recording clock, assist, replay progress), from a :class:`app.tabstate.TickReport`.

One tick in three passes: every tab plans its chair's step (its command, the assist's filter:
:meth:`app.tabstate.TabState.begin_step`); every planned chair steps in one vectorised call
(:func:`casl.simulation.sim.step_many`); every tab records its step and draws it. Each tab is on its
own in each pass: one that raises is logged and left out of this tick, one whose state another
thread holds (a user action under way) is skipped this tick, and one that is drawing a verdict
gets its readouts on a later tick; none of them holds up the others.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

from app.panels.drive import WAITING
from app.scene import HALO_ASSIST, HALO_CORRECTING, HALO_CRASH, HALO_GOAL, HALO_IDLE
from app.tabstate import Mode, StepPlan, TabState, TickReport
from app.viser_compat import one_wake
from casl.simulation.sim import StepResult, step_many

log = logging.getLogger(__name__)

POSE_EVERY = 2  # ticks between pose messages: 25 Hz
TRAIL_EVERY = 10  # ticks between trail and readout updates: 5 Hz
HALOS = {
    "idle": HALO_IDLE,
    "assist": HALO_ASSIST,
    "correcting": HALO_CORRECTING,
    "crash": HALO_CRASH,
    "goal": HALO_GOAL,
    "timeout": HALO_IDLE,  # the time limit: neither a goal nor a crash
    "replay": HALO_ASSIST,
}
if TYPE_CHECKING:
    from app.panels.drive import DrivePanel
    from app.panels.replay import ReplayPanel
    from app.scene import SceneView

TRAIL_COLORS = {Mode.REPLAY: (130, 130, 230), Mode.RECORDING: (245, 140, 20)}


def show_tick(
    scene: SceneView,
    drive: DrivePanel | None,
    replay: ReplayPanel | None,
    r: TickReport,
    k: int,
    state: TabState,
    *,
    stagger: int = 0,
    grouped: bool = False,
) -> bool:
    """Draw ``r`` of tick number ``k`` (``stagger``: the tab's, so that tabs take their turns
    at the 5 Hz extras); returns whether a pose was sent. The trail and the readouts are drawn
    only if no transition has come since the report was made. ``grouped``: the tick holds this
    tab's messages (:func:`app.viser_compat.one_wake`)."""
    k += stagger
    final = r.ended is not None or r.replay_finished
    sent = False
    if r.pose is not None and (k % POSE_EVERY == 0 or final):
        x, y, heading = r.pose.tolist()
        sent = scene.set_pose(x, y, heading, grouped=grouped)
    scene.set_halo(HALOS[r.halo])
    if not state.view_lock.acquire(blocking=False):
        return sent  # an action is drawing its verdict: this tick's trail and readouts wait
    try:
        if state.generation != r.generation:
            return sent  # the run was stopped, discarded or left meanwhile: its verdict stands
        if r.trail is not None:
            scene.draw_trail(r.trail, TRAIL_COLORS[r.mode])
        if not (k % TRAIL_EVERY == 0 or final):
            return sent
        if r.mode is Mode.REPLAY and replay is not None:
            replay.progress(r.t, r.duration, r.number, finished=r.replay_finished)
        elif r.mode is Mode.RECORDING and drive is not None:
            if r.ended is None:
                drive.say(
                    WAITING
                    if r.waiting
                    else f"Recording: {r.t:.1f} s, clearance {max(r.clearance, 0.0):.2f} m"
                )
            if r.executed is not None:  # the readout of the step the chair executed
                drive.show_assist(r.executed)
                if r.executed.result is not None:  # the paths asked and applied, while driving
                    drive.show_correction(r.pose if r.ended is None else None, r.executed.result)
    finally:
        state.view_lock.release()
    return sent


class TickingTab(Protocol):
    """What :func:`run_tick` needs of a tab (:class:`app.session.Session`)."""

    id: int
    state: TabState

    def tick_begin(self, k: int) -> StepPlan | TickReport | None: ...

    def tick_end(self, k: int, report: TickReport, *, grouped: bool = False) -> None: ...


def run_tick(tabs: Sequence[TickingTab], k: int, *, batch: bool = True) -> int:
    """Tick ``k`` of every tab in ``tabs`` (module docstring); returns how many chairs stepped.
    ``batch=False`` steps each chair by its own :meth:`casl.Simulator.step` (the reference)."""
    planned: list[tuple[TickingTab, StepPlan]] = []
    reports: list[tuple[TickingTab, TickReport]] = []
    for tab in tabs:
        try:
            begun = tab.tick_begin(k)
        except Exception:
            log.exception("tick of tab %s failed", tab.id)
            continue
        if isinstance(begun, StepPlan):
            planned.append((tab, begun))
        elif begun is not None:
            reports.append((tab, begun))
    steps = _step_all([plan for _, plan in planned], batch)
    for (tab, plan), step in zip(planned, steps, strict=True):
        if step is None:
            tab.state.abandon(plan)
            continue
        try:
            reports.append((tab, tab.state.finish_step(plan, step)))
        except Exception:
            log.exception("tick of tab %s failed", tab.id)
    clients = [c for tab, _ in reports if (c := getattr(tab, "client", None)) is not None]
    with one_wake(clients) as held:  # one wake of viser's event loop for every tab's drawing
        for tab, report in reports:
            try:
                tab.tick_end(k, report, grouped=held)
            except Exception:
                log.exception("drawing the tick of tab %s failed", tab.id)
    return sum(step is not None for step in steps)


def _step_all(plans: list[StepPlan], batch: bool) -> list[StepResult | None]:
    """Each plan's chair stepped: all in one :func:`casl.simulation.sim.step_many` (which raises
    before any chair moved), else, or if it raised, one by one; None for a chair whose step
    raised."""
    if batch and plans:
        try:
            return list(step_many([p.sim for p in plans], [p.u for p in plans]))
        except Exception:
            log.exception("the batched step failed; stepping the chairs one by one")
    out: list[StepResult | None] = []
    for plan in plans:
        try:
            out.append(plan.sim.step(plan.u))
        except Exception:
            log.exception("a chair's step failed")
            out.append(None)
    return out


__all__ = ["POSE_EVERY", "TRAIL_EVERY", "TickingTab", "run_tick", "show_tick"]
