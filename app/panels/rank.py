"""The *Rank* folder: the runs table, rating a run, the "too close" threshold, the compare
question, deleting a run (after a confirmation)."""

from __future__ import annotations

import html
from typing import TYPE_CHECKING, Any

import viser

from app.profiles import RATINGS, RunView, WorldView
from app.text import md
from casl.active.suggest import ANSWERS, QUESTION
from casl.data.rewards import RATING_WORDS
from casl.storage import StoredRun

if TYPE_CHECKING:
    from app.panels.tab import Tab

CHIP = (
    "display:inline-block;min-width:1.6em;text-align:center;border-radius:4px;"
    "padding:0 5px;margin-right:3px;font-weight:700;"
)
ON = CHIP + "background:#228276;color:#fff;"
OFF = CHIP + "background:#e4e6e8;color:#8a8f96;font-weight:400;"
NONE_MEANS = " <i>nothing counts as too close: a rating only says how much at ease you were</i>"
SCALE = ", ".join(f"{k} = {w}" for k, w in RATING_WORDS.items())
LABEL_WORDS = {"semisafe": "too close", "safe": "safe", "failure": "failed"}
CELL = "padding:1px 7px;white-space:nowrap;text-align:left;"
CONFIRM = ("Yes, delete", "Keep it")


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


# Stored outcomes the table names in other words (the others as they are: goal, stopped).
OUTCOME_WORDS = {"timeout": "timed out"}


def outcome_of(run: RunView) -> str:
    """How the table and the status name a run: failed, goal, stopped, timed out."""
    if run.failed:
        return "failed"
    outcome = run.run.outcome or "success"
    return OUTCOME_WORDS.get(outcome, outcome)


def in_fit(run: RunView) -> bool:
    """A stopped or timed-out run enters the fit only once rated (docs/app.md, "Stopped runs")."""
    return run.label != "unused"


def any_ended_well(runs: list[RunView]) -> bool:
    """Whether some run in the fit did not fail (it reached the goal, or was rated after a stop):
    without one, ``h`` has seen no safe floor."""
    return any(in_fit(r) and not r.failed for r in runs)


def choice_label(run: RunView, rating: int | None) -> str:
    felt = f", rated {rating}" if rating is not None else ", not rated"
    ended = outcome_of(run)
    stopped = f", {ended}" if ended in ("stopped", "timed out") else ""
    return f"Run {run.number} ({run.duration:.1f} s{stopped}{felt})"


def chips(options: list[str], selected: str | None) -> str:
    return "".join(
        f'<span data-selected="{int(o == selected)}" style="{ON if o == selected else OFF}">'
        f"{html.escape(o)}</span>"
        for o in options
    )


class RankPanel:
    def __init__(self, session: Tab):
        self.session = session
        gui = session.gui
        self.choices: dict[str, int] = {}  # label in *Rate run* -> run id
        self.delete_choices: dict[str, int] = {}  # label in *Run to delete* -> run id
        self._ratings: dict[int, int] = {}
        self._comfortable = 1
        self.question: tuple[int, int] | None = None  # run ids (A, B) of the compare question
        self._numbers: dict[int, int] = {}  # run id -> "Run N" of the question's runs
        self.folder: Any = gui.add_folder("Rank", order=5)
        with self.folder:
            self.gui_rate_run: Any = gui.add_dropdown("Rate run", ["no successful run yet"])
            self.gui_rating = gui.add_button_group(
                "Felt safety",
                [str(r) for r in RATINGS],
                hint=f"{SCALE}. Each rating means the same whatever else you rated.",
            )
            self.gui_comfort: Any = gui.add_button_group(
                "Too close for me below",
                ["none", *[str(r) for r in RATINGS[1:]]],
                hint="runs rated below this felt too close to you (3 unless you change it: 1 and "
                "2); none: nothing felt too close (the fit labels them semisafe)",
            )
            self.gui_selected = gui.add_html("")
            self.gui_question = gui.add_markdown("", visible=False)
            self.gui_answer: Any = gui.add_button_group(
                QUESTION,
                list(ANSWERS),
                visible=False,
                hint="your answer orders the two runs within their rating",
            )
            self.gui_runs = gui.add_html("No runs yet.")
            self.gui_delete_run: Any = gui.add_dropdown("Run to delete", ["no run yet"])
            self.gui_delete = gui.add_button(
                "Delete run",
                icon=viser.Icon.TRASH,
                color="red",
                hint="asks first; then removes the run and its samples, and the model refits",
            )
            self.gui_confirm_text = gui.add_markdown("", visible=False)
            self.gui_confirm: Any = gui.add_button_group(
                "Delete it?", list(CONFIRM), visible=False, hint="a deleted run cannot be restored"
            )
        self.pending: int | None = None  # the run id *Delete run* asked about

    def handles(self) -> list[Any]:
        return [self.folder]

    def wire(self) -> None:
        on = self.session.on_user
        on(self.gui_rating, self._rate_clicked, kind="on_click")
        on(self.gui_comfort, self._comfort_clicked, kind="on_click")
        on(self.gui_rate_run, lambda _: self._show_selected())
        on(self.gui_delete, lambda _: self._delete_clicked(), kind="on_click")
        on(self.gui_confirm, self._confirm_clicked, kind="on_click")
        on(self.gui_answer, self._answer_clicked, kind="on_click")

    @staticmethod
    def status_line(view: WorldView) -> str:
        """``Runs: N (F failed, S successful[, T stopped][, U timed out], not in the fit) · model:
        ...``: a stopped or timed-out run nobody rated is not in the fit."""
        failed = view.n_failed
        waiting = [outcome_of(r) for r in view.runs if not in_fit(r)]
        unused = len(waiting)
        counts = [f"{waiting.count(w)} {w}" for w in dict.fromkeys(waiting)]
        stopped = f", {', '.join(counts)}, not in the fit" if unused else ""
        # "fitting…" takes the place of the latency, so the line does not grow by a line (and
        # move the pad under the pointer) while a fit runs
        if view.fitting:
            latency = " · **fitting…**"
        elif view.last_latency:
            latency = f" · shown {view.last_latency:.2f} s after the change"
        else:
            latency = ""
        return (
            f"Runs: {len(view.runs)} ({failed} failed, {len(view.runs) - failed - unused} "
            f"successful{stopped}) · model: {md(view.status)}{latency}"
        )

    def show(self, view: WorldView, ratings: dict[int, int], comfortable: int) -> None:
        """The runs table; an assisted run's cell reads ``corrected% · agreement``."""
        self._ratings, self._comfortable = ratings, comfortable
        head = ["#", "result", "time", "clearance", "assist", "rated", "reward"]
        rows = []
        for r in reversed(view.runs):
            rating = ratings.get(r.id)
            words = LABEL_WORDS.get(r.label, r.label)
            reward = f"{r.reward:.2f} {words}" if in_fit(r) else "not in fit"
            cells = [
                str(r.number),
                outcome_of(r),
                f"{r.duration:.1f}s",
                fmt(r.run.clearance, "m"),
                assist_cell(r.run),
                "–" if rating is None else str(rating),
                reward,
            ]
            rows.append(
                "<tr>"
                + "".join(f'<td style="{CELL}">{html.escape(c)}</td>' for c in cells)
                + "</tr>"
            )
        header = (
            "<tr>"
            + "".join(f'<th style="{CELL}border-bottom:1px solid #bbb;">{h}</th>' for h in head)
            + "</tr>"
        )
        self.gui_runs.content = (
            f'<table style="border-collapse:collapse;font-size:0.8em;">{header}{"".join(rows)}</table>'
            if view.runs
            else "No runs yet."
        )
        rateable = [r for r in reversed(view.runs) if not r.failed]
        self.choices = refill(
            self.gui_rate_run,
            self.choices,
            {choice_label(r, ratings.get(r.id)): r.id for r in rateable},
            "no successful run yet",
        )
        self.delete_choices = refill(
            self.gui_delete_run,
            self.delete_choices,
            {
                f"Run {r.number} ({outcome_of(r)}, {r.duration:.1f} s)": r.id
                for r in reversed(view.runs)
            },
            "no run yet",
        )
        self.gui_comfort.value = "none" if comfortable <= 1 else str(comfortable)
        self._show_selected()

    def _show_selected(self) -> None:
        """The rating of the run picked and the threshold, shown as selected chips."""
        run_id = self.choices.get(str(self.gui_rate_run.value))
        rating = self._ratings.get(run_id) if run_id is not None else None
        threshold = "none" if self._comfortable <= 1 else str(self._comfortable)
        which = (
            str(self.gui_rate_run.value).split(" (")[0] if run_id is not None else "no run picked"
        )
        self.gui_selected.content = (
            f'<div style="font-size:0.85em;line-height:1.9">{html.escape(which)} felt: '
            f"{chips([str(r) for r in RATINGS], None if rating is None else str(rating))}"
            f"{'' if rating is not None else ' <i>not rated</i>'}<br>"
            f"Too close below: {chips(['none', *[str(r) for r in RATINGS[1:]]], threshold)}"
            f"{NONE_MEANS if threshold == 'none' else ''}</div>"
        )

    def select(self, run_id: int) -> None:
        """Pick ``run_id`` in *Rate run*, if it is offered there."""
        label = next((lab for lab, rid in self.choices.items() if rid == run_id), None)
        if label is not None:
            self.gui_rate_run.value = label
            self._show_selected()

    def _rate_clicked(self, value: str) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        run_id = self.choices.get(str(self.gui_rate_run.value))
        if run_id is None:
            s.notify("Nothing to rate", "Finish a run at the goal first.", error=True)
            return
        s.hub.rate(s.world, run_id, int(value))

    def show_question(self, view: WorldView) -> None:
        """The best compare question of the latest fit (:func:`casl.suggest`) between two runs of
        this world the person gave the same rating (elsewhere the ratings answer it already);
        hidden when there is none."""
        by_name = {r.run.name: r for r in view.runs}
        product = view.product
        rated = self._ratings
        asked = next(
            (
                q
                for q in (product.suggestions if product else ())
                if q.kind == "compare"
                and all(n in by_name and by_name[n].id in rated for n in q.runs)
                and len({rated[by_name[n].id] for n in q.runs}) == 1
            ),
            None,
        )
        if asked is None:
            self.question = None
            self.gui_question.visible = self.gui_answer.visible = False
            return
        a, b = (by_name[n] for n in asked.runs)
        self.question = (a.id, b.id)
        self._numbers = {a.id: a.number, b.id: b.number}
        rating = rated[a.id]
        self.gui_question.content = (
            f"**Compare:** you rated Run {a.number} and Run {b.number} both {rating} "
            f"({RATING_WORDS[rating]}), and they passed the same floor. Which felt safer? "
            f"A = Run {a.number} ({a.duration:.1f} s), B = Run {b.number} ({b.duration:.1f} s)."
        )
        self.gui_question.visible = self.gui_answer.visible = True

    def _answer_clicked(self, value: str) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        if self.question is None:
            s.notify("No question", "There is nothing to compare right now.", error=True)
            return
        a, b = self.question
        s.hub.compare(s.world, a, b, value)  # type: ignore[arg-type]
        na, nb = (f"Run {self._numbers.get(i, '?')}" for i in (a, b))
        said = {
            "A": f"{na} felt safer than {nb}",
            "B": f"{nb} felt safer than {na}",
        }.get(value, f"{na} and {nb} felt about the same")
        s.notify("Answer recorded", f"{said}; the model refits.")

    def _comfort_clicked(self, value: str) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        s.hub.set_comfortable_from(s.world, 1 if value == "none" else int(value))

    def _delete_clicked(self) -> None:
        """Ask first: the run picked in *Run to delete* is named, and nothing goes until *Yes,
        delete*."""
        s = self.session
        label = str(self.gui_delete_run.value)
        run_id = self.delete_choices.get(label)
        if run_id is None:
            s.notify("Nothing to delete", "This world has no runs.", error=True)
            return
        self.pending = run_id
        self.gui_confirm_text.content = (
            f"**Delete {md(label)}?** Its samples go too, and the model refits without it."
        )
        self.gui_confirm_text.visible = self.gui_confirm.visible = True

    def _confirm_clicked(self, value: str) -> None:
        s = self.session
        assert s.hub is not None and s.world is not None
        run_id, self.pending = self.pending, None
        self.gui_confirm_text.visible = self.gui_confirm.visible = False
        if value != CONFIRM[0] or run_id is None:
            return
        label = next((lab for lab, rid in self.delete_choices.items() if rid == run_id), None)
        if label is None:
            s.notify("Nothing deleted", "That run is gone already.", error=True)
            return
        s.hub.delete_run(s.world, run_id)
        s.notify("Run deleted", f"{label} was deleted; the model refits without it.")


def assist_cell(run: StoredRun) -> str:
    """``off``, or for an assisted run the share of steps the assist corrected and the agreement
    of what it applied with what was asked (:mod:`casl.assessment.shared_control`): ``23% ·
    0.95``."""
    if not run.assist:
        return "off"
    figures = run.metadata.get("shared_control") or {}
    share, agreement = figures.get("corrected_share"), figures.get("agreement")
    if share is None:
        return "on"
    return (
        f"{100 * share:.0f}% · {agreement:.2f}" if agreement is not None else f"{100 * share:.0f}%"
    )
