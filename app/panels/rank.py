"""The *Rank* folder: the runs table, rating a successful run, and the "too close" threshold."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.profiles import RATINGS, RunView, WorldView
from app.text import md

if TYPE_CHECKING:
    from app.session import Session


def fmt(x: float | None, unit: str = "", digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}{unit}"


def refill(dropdown: Any, old: dict[str, int], new: dict[str, int], empty: str) -> dict[str, int]:
    """New options for a dropdown of runs, keeping the run that was selected (its label may
    have changed, e.g. from "not rated" to "rated 4")."""
    selected = old.get(str(dropdown.value))
    options = list(new) or [empty]
    keep = next((label for label, rid in new.items() if rid == selected), options[0])
    if tuple(options) != tuple(dropdown.options):
        dropdown.options = options
    if dropdown.value != keep:
        dropdown.value = keep
    return new


def choice_label(run: RunView, rating: int | None) -> str:
    felt = f", rated {rating}" if rating is not None else ", not rated"
    return f"Run {run.number} ({run.duration:.1f} s{felt})"


class RankPanel:
    def __init__(self, session: Session):
        self.session = session
        gui = session.gui
        self.choices: dict[str, int] = {}  # label in *Rate run* -> run id
        self.folder: Any = gui.add_folder("Rank", order=5)
        with self.folder:
            self.gui_rate_run: Any = gui.add_dropdown("Rate run", ["no successful run yet"])
            self.gui_rating = gui.add_button_group("Felt safety", [str(r) for r in RATINGS],
                                                   hint="1 = far too close for me, 5 = relaxed")
            self.gui_comfort: Any = gui.add_button_group(
                "Too close for me below", ["none", *[str(r) for r in RATINGS[1:]]],
                hint="runs rated below this felt too close (semisafe)")
            self.gui_runs = gui.add_markdown("No runs yet.")

    def wire(self) -> None:
        on = self.session.on_user
        on(self.gui_rating, self._rate_clicked, kind="on_click")
        on(self.gui_comfort, self._comfort_clicked, kind="on_click")

    def show(self, view: WorldView, ratings: dict[int, int], comfortable: int) -> None:
        rows = ["| # | outcome | time | min clearance | assist | rating | reward |",
                "|---|---|---|---|---|---|---|"]
        for r in reversed(view.runs):
            outcome = "failed" if r.failed else (r.run.outcome or "success")
            rating = ratings.get(r.id)
            rows.append(f"| {r.number} | {md(outcome)} | {r.duration:.1f} s | "
                        f"{fmt(r.run.clearance, ' m')} | {'on' if r.run.assist else 'off'} | "
                        f"{rating if rating is not None else '–'} | {r.reward:.2f} ({md(r.label)}) |")
        self.gui_runs.content = "\n".join(rows) if view.runs else "No runs yet."
        successes = [r for r in reversed(view.runs) if not r.failed]
        self.choices = refill(
            self.gui_rate_run, self.choices,
            {choice_label(r, ratings.get(r.id)): r.id for r in successes},
            "no successful run yet")
        self.gui_comfort.value = "none" if comfortable <= 1 else str(comfortable)

    def select(self, run_id: int) -> None:
        """Pick ``run_id`` in *Rate run*, if it is offered there."""
        label = next((lab for lab, rid in self.choices.items() if rid == run_id), None)
        if label is not None:
            self.gui_rate_run.value = label

    def _rate_clicked(self, value: str) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        run_id = self.choices.get(str(self.gui_rate_run.value))
        if run_id is None:
            s.notify("Nothing to rate", "Finish a run at the goal first.", error=True)
            return
        s.hub.rate(s.world, run_id, int(value))

    def _comfort_clicked(self, value: str) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        s.hub.set_comfortable_from(s.world, 1 if value == "none" else int(value))
