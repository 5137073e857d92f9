"""The *Replay* folder: pick a stored run and play it back on the floor."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import viser

from app.panels.rank import refill
from app.profiles import WorldView

if TYPE_CHECKING:
    from app.panels.tab import Tab


class ReplayPanel:
    def __init__(self, session: Tab):
        self.session = session
        gui = session.gui
        self.choices: dict[str, int] = {}  # label in *Replay run* -> run id
        self.folder: Any = gui.add_folder("Replay", order=7, expand_by_default=False)
        with self.folder:
            self.gui_replay_run: Any = gui.add_dropdown("Replay run", ["no run yet"])
            self.gui_replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY)
            self.gui_replay_stop = gui.add_button("Stop replay", icon=viser.Icon.PLAYER_STOP)
            self.gui_replay_status = gui.add_markdown("Pick a run and press **Replay**.")

    def handles(self) -> list[Any]:
        return [self.folder]

    def wire(self) -> None:
        on = self.session.on_user
        on(self.gui_replay, lambda _: self._replay_clicked(), kind="on_click")
        on(self.gui_replay_stop, lambda _: self.stop(), kind="on_click")

    def show(self, view: WorldView) -> None:
        self.choices = refill(
            self.gui_replay_run,
            self.choices,
            {
                f"Run {r.number} ({'failed' if r.failed else r.run.outcome})": r.id
                for r in reversed(view.runs)
            },
            "no run yet",
        )

    def _replay_clicked(self) -> None:
        run_id = self.selected()
        if run_id is None:
            self.session.notify("Nothing to replay", "Record a run first.", error=True)
            return
        s = self.session
        assert s.hub is not None and s.world is not None
        run = s.hub.run_view(s.world.name, run_id)
        if run is None:
            return
        refused = s.state.start_replay(run.states, run.run.dt, run.number)
        if refused is not None:
            s.notify("Replay not started", refused, error=True)
            return
        self.progress(0.0, run.duration, run.number)

    def stop(self) -> None:
        if self.session.state.stop_replay():
            with self.session.state.view_lock:
                self.session.scene.draw_trail(None)
            self.session.place_at_start()
            self.say("Replay stopped.")

    def say(self, text: str) -> None:
        with self.session.state.view_lock:  # see DrivePanel.say
            self.gui_replay_status.content = text

    def progress(self, t: float, duration: float, number: int, *, finished: bool = False) -> None:
        """How far the replay of run ``number`` has got, as seconds and a bar of 20 cells."""
        if finished:
            self.say(f"Replay of run {number} finished ({duration:.1f} s).")
            return
        done = 0.0 if duration <= 0 else min(1.0, t / duration)
        bar = "▰" * round(20 * done) + "▱" * (20 - round(20 * done))
        self.say(f"Replaying run {number}: {t:.1f} / {duration:.1f} s {bar} {100 * done:.0f}%")

    def selected(self) -> int | None:
        """The id of the run picked in *Replay run*, if any."""
        return self.choices.get(str(self.gui_replay_run.value))
