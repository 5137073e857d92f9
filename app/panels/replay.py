"""The *Replay* folder: pick a stored run and play it back on the floor."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import viser

from app.panels.rank import refill
from app.profiles import WorldView

if TYPE_CHECKING:
    from app.session import Session


class ReplayPanel:
    def __init__(self, session: Session):
        self.session = session
        gui = session.gui
        self.choices: dict[str, int] = {}  # label in *Replay run* -> run id
        self.folder: Any = gui.add_folder("Replay", order=7, expand_by_default=False)
        with self.folder:
            self.gui_replay_run: Any = gui.add_dropdown("Replay run", ["no run yet"])
            self.gui_replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY)
            self.gui_replay_stop = gui.add_button("Stop replay", icon=viser.Icon.PLAYER_STOP)

    def wire(self) -> None:
        on = self.session.on_user
        on(self.gui_replay, lambda _: self.session.start_replay(), kind="on_click")
        on(self.gui_replay_stop, lambda _: self.session.stop_replay(), kind="on_click")

    def show(self, view: WorldView) -> None:
        self.choices = refill(
            self.gui_replay_run, self.choices,
            {f"Run {r.number} ({'failed' if r.failed else r.run.outcome})": r.id
             for r in reversed(view.runs)},
            "no run yet")

    def selected(self) -> int | None:
        """The id of the run picked in *Replay run*, if any."""
        return self.choices.get(str(self.gui_replay_run.value))
