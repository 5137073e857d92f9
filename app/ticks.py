"""What one tick of a tab looks like on screen: the chair's pose and ring, the trail, and the
5 Hz readouts (recording clock, assist, replay progress), from a :class:`app.tabstate.TickReport`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.panels.drive import WAITING
from app.scene import HALO_ASSIST, HALO_CORRECTING, HALO_CRASH, HALO_GOAL, HALO_IDLE
from app.tabstate import Mode, TabState, TickReport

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
) -> bool:
    """Draw ``r`` (tick number ``k``, staggered by tab); returns whether a pose was sent. The trail
    and the readouts are drawn only if no transition has come since the report was made."""
    final = r.ended is not None or r.replay_finished
    sent = False
    if r.pose is not None and (k % POSE_EVERY == 0 or final):
        sent = scene.set_pose(float(r.pose[0]), float(r.pose[1]), float(r.pose[2]))
    scene.set_halo(HALOS[r.halo])
    with state.view_lock:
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
    return sent


__all__ = ["POSE_EVERY", "TRAIL_EVERY", "show_tick"]
