"""Storing a run that ended, on the app's I/O thread, and telling its tab what happened."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

from app.profiles import ProfileHub
from casl.errors import CaslError
from casl.sim import Simulator

if TYPE_CHECKING:
    from app.session import Session

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EndedRun:
    """What is needed to store a run, captured when it ends (the tab may change world or close
    before the I/O thread gets to it)."""

    sim: Simulator
    reason: str
    hub: ProfileHub
    storage_session: int | None
    assist_steps: int
    corrected_steps: int
    steps: int
    start_index: int


def store_run(session: Session, ended: EndedRun) -> None:
    """On the I/O thread: store the run that just ended, then show what happened. A run that
    ended is stored even if its tab has closed meanwhile."""
    sim = ended.sim
    try:
        outcome = sim.outcome or ("timeout" if sim.done else ended.reason)
        states, controls = sim.trajectory()
        if len(states) < 2:
            session.drive_ui.say("Nothing stored: the chair never moved.")
            return
        stored = ended.hub.add_run(
            sim.world, states, controls, outcome=outcome, dt=sim.dt,
            clearance=max(sim.min_clearance, 0.0), session_id=ended.storage_session,
            assist=ended.assist_steps > 0, dynamics_params=sim.dynamics.params(),
            metadata={"assist_steps": ended.assist_steps, "corrected_steps": ended.corrected_steps,
                      "steps": ended.steps, "start": ended.start_index,
                      **({"contact": sim.contact.tolist()} if sim.contact is not None else {})},
        )
        if session.mode == "closed" or session.world is None or session.world.name != sim.world.name:
            return
        view = ended.hub.view(sim.world.name)
        number = next((r.number for r in view.runs if r.id == stored.id), len(view.runs))
        verdict = {"collision": "failure (collision)", "goal": "success (goal reached)",
                   "timeout": "time limit reached", "stopped": "stopped by you"}.get(outcome, outcome)
        text = f"Run {number} stored: {verdict} after {sim.t:.1f} s."
        if not stored.failed:
            text += " How safe did it feel? Rate it under **Rank**."
            if session.rank_panel is not None:
                session.rank_panel.select(stored.id)
        session.drive_ui.say_verdict(text)
    except CaslError as exc:
        session.notify("Run not stored", str(exc), error=True)
    except Exception as exc:
        log.exception("storing a run failed")
        session.notify("Run not stored", f"unexpected error: {exc}", error=True)
    finally:
        with session._lock:
            if session.mode == "saving":
                session.mode = "idle"
        if session.mode != "closed":
            session.drive_ui.buttons_idle()
