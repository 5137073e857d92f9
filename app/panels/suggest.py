"""The *Suggest* folder: *Suggest next run* shows a ghost chair where the next run should start,
with its target, and why (:func:`casl.suggest`, computed in the fit process after each refit);
*Start from here* puts the chair there for the next run."""

from __future__ import annotations

import html
import re
from typing import TYPE_CHECKING, Any

import viser

from app.panels.drive import SUGGESTED_START
from casl.active.suggest import Suggestion, suggest
from casl.data.world import Pose

if TYPE_CHECKING:
    from app.panels.tab import Tab
    from app.profiles import WorldView

WAITING = "Working out what to drive next (after the refit)…"
# Why a drive is suggested, in plain words, by how casl.active.suggest's reason begins (the reason
# itself, with h, its coordinates and the score, stays in the tooltip).
WHY = (
    (
        "Nothing is learned yet",
        "Nothing is learned yet: a run that passes close to something teaches the most.",
    ),
    (
        "A failed run passed here",
        "A run crashed near here, and the map cannot tell yet what was to blame.",
    ),
    (
        "No run has been here yet",
        "No run has been here yet: a run past it shows how close to it you are comfortable.",
    ),
    ("The map is least sure", "The map is least sure of this part of the floor."),
    ("The map is unsure", "The map is unsure here: few runs passed this way."),
)
_CLEARANCE = re.compile(r"(\d+\.\d+) m from the nearest obstacle")


def plain_reason(suggestion: Suggestion) -> str:
    """What the *Suggest* folder says of a drive suggestion: why, and what to do, without h, sigma,
    scores or coordinates (the ghost chair and the ring show where)."""
    why = next((say for head, say in WHY if suggestion.reason.startswith(head)), "")
    gap = _CLEARANCE.search(suggestion.reason)
    near = f", passing about {gap.group(1)} m from the nearest obstacle" if gap else ""
    return (
        f"{why} Start at the ghost chair (it faces the way to go) and drive through the ring"
        f"{near}; then rate how it felt."
    ).strip()


class SuggestPanel:
    def __init__(self, session: Tab):
        self.session = session
        gui = session.gui
        self.shown: Suggestion | None = None
        self._next = 0  # which drive suggestion the next press shows
        self._waiting = False
        self.folder: Any = gui.add_folder("Suggest", order=4.5)
        with self.folder:
            self.gui_suggest = gui.add_button(
                "Suggest next run",
                icon=viser.Icon.BULB,
                hint="where a run would teach the map the most; press again for another",
            )
            self.gui_reason = gui.add_html("")
            self.gui_here = gui.add_button(
                "Start from here",
                icon=viser.Icon.MAP_PIN,
                disabled=True,
                hint="the next run starts at the ghost chair",
            )

    def handles(self) -> list[Any]:
        return [self.folder]

    def wire(self) -> None:
        on = self.session.on_user
        on(self.gui_suggest, lambda _: self.suggest_clicked(), kind="on_click")
        on(self.gui_here, lambda _: self.start_here_clicked(), kind="on_click")

    def suggest_clicked(self) -> None:
        s = self.session
        if s.hub is None or s.world is None:
            return
        view = s.hub.view(s.world.name)
        drives = self._drives(view)
        if drives:
            self.show(drives[self._next % len(drives)])
            self._next += 1
            return
        if not view.runs:  # nothing to fit: the world alone says where to go
            empty = s.hub.store.dataset(s.world.name)
            self.show(suggest(empty, s.world, k=1, kinds=["drive"])[0])
            return
        self._waiting = True  # a stored model carries no suggestions: refit
        self.gui_reason.content = _para(WAITING)
        if not view.fitting:
            s.hub.request_fit(s.world)

    def model_changed(self, view: WorldView) -> None:
        """A new model: its suggestions replace the old; a press that waited for them is
        answered."""
        self._next = 0
        if self._waiting:
            drives = self._drives(view)
            if drives:
                self._waiting = False
                self.show(drives[0])
                self._next = 1
            elif view.error is not None:
                self._waiting = False
                self.gui_reason.content = _para(f"No suggestion: {view.error}")

    @staticmethod
    def _drives(view: WorldView) -> list[Suggestion]:
        product = view.product
        return [x for x in (product.suggestions if product else ()) if x.kind == "drive"]

    def show(self, suggestion: Suggestion) -> None:
        assert suggestion.start is not None and suggestion.target is not None
        self.shown = suggestion
        start, target = suggestion.start, suggestion.target
        self.session.scene.draw_suggestion(
            (start.x, start.y, start.heading), (*target.center, target.radius)
        )
        self.gui_reason.content = _para(
            plain_reason(suggestion), f"{suggestion.reason} (score {suggestion.score:.2f})"
        )
        self.gui_here.disabled = False

    def start_here_clicked(self) -> None:
        s = self.session
        if self.shown is None or self.shown.start is None:
            s.notify("No suggestion yet", "Press Suggest next run first.", error=True)
            return
        start = self.shown.start
        back = "Pick a number in Start pose to go back to the world's starts."
        if s.state.start_here(Pose(x=start.x, y=start.y, heading=start.heading)):
            s.place_at_start()
            s.notify(
                "Start from here",
                f"The chair is on the ghost chair, facing its ring: the next run starts there "
                f"(Start pose: {SUGGESTED_START}). {back}",
            )
        else:
            s.show_start()
            s.notify(
                "Start from here",
                f"The next run starts at the ghost chair (Start pose: {SUGGESTED_START}), once "
                f"this one is over. {back}",
            )

    def clear(self) -> None:
        """Another world: no ghost, nothing waiting."""
        self.shown = None
        self._waiting = False
        self._next = 0
        self.gui_reason.content = ""
        self.gui_here.disabled = True
        self.session.scene.draw_suggestion(None, None)


def _para(text: str, tooltip: str | None = None) -> str:
    """``text`` as the folder's paragraph; ``tooltip`` (the library's full reason) on hover."""
    title = f' title="{html.escape(tooltip)}"' if tooltip else ""
    return f'<div style="font-size:0.85em;line-height:1.35"{title}>{html.escape(text)}</div>'
