"""Storing a run that ended, on the app's I/O thread, and telling its tab what happened."""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any, Protocol

from app.profiles import ProfileHub
from app.tabstate import EndedRun
from casl.core.errors import CaslError
from casl.storage import FIT_ONCE_RATED

log = logging.getLogger(__name__)

VERDICTS = {
    "collision": "failure (collision)",
    "goal": "success (goal reached)",
    "timeout": "timed out",
    "stopped": "stopped by you",
}


@dataclass(frozen=True)
class StoredVerdict:
    """What became of an ended run: ``text`` for the drive status, or ``error``."""

    world: str
    text: str
    run_id: int | None = None
    rateable: bool = False
    error: str | None = None


class RunSink(Protocol):
    def run_stored(self, verdict: StoredVerdict) -> None: ...


class EndingTab(RunSink, Protocol):
    """What :func:`hand_over` needs of a tab."""

    screen: Any
    app: Any

    def notify(self, title: str, body: str, *, error: bool = False, keep: bool = False) -> None: ...


def hand_over(
    tab: EndingTab,
    ended: EndedRun,
    because: str | None,
    hub: ProfileHub,
    storage_session: int | None,
) -> None:
    """Send a run that ended to the I/O thread, or say at once that there is nothing to store;
    ``because``: why it ended early (a world change, a profile switch), said in a notification."""
    if not ended.moved:  # nothing to store: the tab is idle again at once
        if because is not None:
            tab.notify(
                "Run discarded", f"The run had not started moving when {because}.", keep=True
            )
        tab.run_stored(StoredVerdict(ended.world.name, "Nothing stored: the chair never moved."))
        return
    if because is not None:
        tab.notify(
            "Run stored as stopped",
            f"The run being recorded was stored because {because}.",
            keep=True,
        )
    if tab.screen is not None:
        tab.screen.drive.buttons_saving()
    tab.app.io.submit(store_run, tab, ended, hub, storage_session, because)


def store_run(
    tab: RunSink,
    ended: EndedRun,
    hub: ProfileHub,
    storage_session: int | None,
    because: str | None = None,
) -> None:
    """On the I/O thread: store the run that ended (in the world, profile and storage session it
    was driven in, even if the tab has moved on), then tell the tab. The tab always hears back,
    so that its buttons are freed whatever happened. ``because``: why the app stopped it (a world
    change, a profile switch), said instead of "stopped by you"."""
    sim, world = ended.sim, ended.world.name
    try:
        outcome = sim.outcome or ended.reason
        states, controls = sim.trajectory()
        if len(states) < 2:
            verdict = StoredVerdict(world, "Nothing stored: the chair never moved.")
        else:
            stored = hub.add_run(
                sim.world,
                states,
                controls,
                outcome=outcome,
                dt=sim.dt,
                clearance=max(sim.min_clearance, 0.0),
                session_id=storage_session,
                assist=ended.assist_steps > 0,
                dynamics_params=sim.dynamics.params(),
                metadata={
                    "assist_steps": ended.assist_steps,
                    "corrected_steps": ended.corrected_steps,
                    "steps": ended.steps,
                    "start": ended.start_index,
                    **({"contact": sim.contact.tolist()} if sim.contact is not None else {}),
                    **(
                        {"shared_control": asdict(ended.shared)} if ended.shared is not None else {}
                    ),
                },
            )
            view = hub.view(world)
            number = next((r.number for r in view.runs if r.id == stored.id), len(view.runs))
            said = VERDICTS.get(outcome, outcome)
            if outcome == "stopped" and because is not None:
                said = f"stopped because {because}"
            text = f"Run {number} stored: {said} after {sim.t:.1f} s."
            if outcome in FIT_ONCE_RATED:
                text += " Not in the fit unless you rate it under **Rank**."
            elif not stored.failed:
                text += " How safe did it feel? Rate it under **Rank**."
            verdict = StoredVerdict(world, text, stored.id, not stored.failed)
    except CaslError as exc:
        verdict = StoredVerdict(world, "", error=str(exc))
    except Exception as exc:
        log.exception("storing a run failed")
        verdict = StoredVerdict(world, "", error=f"unexpected error: {exc}")
    tab.run_stored(verdict)


__all__ = ["StoredVerdict", "store_run"]
