"""The *Safety assist* readout: what the person asked, what the chair did in the step it executed,
and why, in plain words.

Pure: an :class:`AssistInfo` (the assist's state) and an :class:`ExecutedStep` (one step of the
chair) in, one line of markdown out; no viser, no lock, so every wording is testable without a
browser. The rules it keeps:

- it is computed from the step the chair executed (``done`` is what the simulator applied), so it
  never says "not correcting" while what was done differs from what was asked;
- a command the assist cut a moment ago, which the chair is still getting back up to (it
  accelerates at a bounded rate), is still "correcting";
- once the run has ended it says nothing about correcting, and the share of corrected steps is
  that of the run being recorded only (a new run or a world change starts from none);
- where the assist holds the chair (:func:`held`), it names the way out the filter finds
  (:func:`way_out_words`: "turn right to get out"), or, with none, that switching the assist off
  lets the person drive out; where the assist itself turns the chair toward the way out
  (``casl.FilterConfig.steer_when_held``, ``FilterResult.steered``), it says so ("turning left
  to get out").
"""

from __future__ import annotations

from dataclasses import dataclass

from app.text import md
from casl.filter import FilterResult, WayOut
from casl.filter.config import held_speed

TOLERANCE = 0.005  # [m/s], [rad/s]: the smallest difference the readout's two decimals show
RECENT_CUT = 0.5  # [s]: a chair still behind the command this soon after a cut is being corrected
HELD_SHARE = 0.25  # a cut that lets through at most this share of the asked speed holds the chair

ASSIST_READY = "ready"  # AssistInfo.note of an assist with nothing to add
# ... of one whose fit has no run that ended well: h has seen no safe floor, so it is below the
# level wherever the chair is and the assist can only hold it there (or least unsafe).
# The assist keeps every point of the chair from getting closer (casl.FilterConfig's "hold"):
# it lets the chair turn on the spot and move only where it gets no closer to the red.
NO_SAFE_RUN = (
    "no run in the fit has reached the goal or been rated yet, so h knows no safe floor: the "
    "assist lets the chair turn on the spot, and move only where it gets no closer to the red; "
    "switch the assist off and record a run that reaches the goal"
)
# ... where the way out is forward and the person already asks forward
KEEP_FORWARD = "keep driving forward to get out"
# ... where the assist holds the chair and no move it lets through gets it out
NO_WAY_OUT = (
    "nothing the assist lets through gets the chair out from here: switch Safety assist off to "
    "drive out yourself"
)


@dataclass(frozen=True)
class AssistInfo:
    """The assist's state, as the readout needs it."""

    on: bool
    note: str  # ASSIST_READY, NO_SAFE_RUN, or why there is no filter
    ready: bool
    corrected: int  # steps of the run being recorded that the assist cut
    assisted: int  # steps of the run being recorded that went through the assist
    top_speed: float | None = None  # [m/s] the assist's (casl.FilterConfig.braking)
    level: float | None = None  # the level of h the assist keeps (casl.FilterConfig.level)
    recording: bool = False  # a run is being recorded (else the counts are of no run)
    # [m/s] below the level, the chair may still go on toward a surface this fast (a margins
    # model's assist: casl.FilterConfig.creep_speed); None: below the level it is held
    creep_speed: float | None = None


@dataclass(frozen=True)
class ExecutedStep:
    """One step the chair executed: ``asked`` is the person's command ``(v [m/s], omega
    [rad/s])`` before any limit, ``done`` what the simulator applied; ``result`` the assist's
    step (None: the assist is off or has no model); ``since_cut`` [s] since the assist last cut
    a command in this run (None: not yet); ``ended`` the run's outcome if this step ended it."""

    asked: tuple[float, float]
    done: tuple[float, float]
    result: FilterResult | None = None
    since_cut: float | None = None
    ended: str | None = None
    # Where the assist holds the chair (held()): the way out in plain words (way_out_words), shown
    # with the cut; None: not held, or not looked for in this step.
    way_out: str | None = None


def held(
    asked: tuple[float, float], result: FilterResult | None, creep_speed: float | None = None
) -> bool:
    """Whether the assist holds the chair in this step: it cut the asked speed (or, asked only to
    turn, the turn) to at most :data:`HELD_SHARE` of it, with or without a safe input. A cut that
    steers round an obstacle at speed is no hold, nor is a chair too fast to brake in one step
    (no safe input within its acceleration limits) that the assist slows. With a
    ``creep_speed`` (:attr:`AssistInfo.creep_speed`) the chair let on at a creep below the level
    is not held either: held is the assist's own test, by which it turns the chair
    (``casl.filter.config.held_speed``)."""
    if result is None or not result.active:
        return False
    av, aw = asked
    if abs(av) > TOLERANCE and creep_speed:
        return abs(float(result.u[0])) <= held_speed(abs(av), creep_speed)
    if abs(av) > TOLERANCE:
        return abs(float(result.u[0])) <= HELD_SHARE * abs(av)
    return abs(aw) > TOLERANCE and abs(float(result.u[1])) <= HELD_SHARE * abs(aw)


def way_out_words(out: WayOut | None, asked: tuple[float, float] = (0.0, 0.0)) -> str:
    """The readout's words for the way out the filter found (``casl.filter.way_out``), or, with
    none, that switching the assist off lets the person drive out. Forward while the person asks
    forward: what holds the chair is its own motion (a turn still dying away), so keep going."""
    if out is None:
        return NO_WAY_OUT
    if out.move == "forward" and asked[0] > TOLERANCE:
        return KEEP_FORWARD
    return out.words


def assist_readout(info: AssistInfo, step: ExecutedStep | None) -> str:
    """The *Safety assist* readout for the assist's state and the chair's last ``step`` (None: no
    step of this run yet, or nothing to say about one)."""
    if not info.on:
        return "Safety assist: off"
    if not info.ready:
        return f"Safety assist: on, waiting ({md(info.note)})"
    driving = step is not None and step.ended is None and step.result is not None
    text = _step_text(info, step) if driving and step is not None else "Safety assist: on"
    if driving and info.recording and info.assisted:
        text += f" · corrected {100 * info.corrected / info.assisted:.0f}% of this run"
    if info.note != ASSIST_READY:
        text += f" · {md(info.note)}"
    return text


def _step_text(info: AssistInfo, step: ExecutedStep) -> str:
    """What the assist did in ``step`` (which has a filter result and did not end the run)."""
    r = step.result
    assert r is not None
    (av, aw), (dv, dw) = step.asked, step.done
    numbers = f"asked speed {av:.2f} m/s, turn {aw:.2f} rad/s; done {dv:.2f} m/s, {dw:.2f} rad/s"
    h = f"h = {r.h:.2f}"
    same = abs(av - dv) <= TOLERANCE and abs(aw - dw) <= TOLERANCE
    behind = abs(dv) < abs(av) - TOLERANCE or abs(dw) < abs(aw) - TOLERANCE
    way_out = f" · **{md(step.way_out)}**" if step.way_out else ""
    if r.active and not r.feasible:
        return (
            f"Safety assist: **no safe input** here · {numbers} · every input takes the chair "
            f"closer than your runs say is safe: it does what takes it least close ({h}){way_out}"
        )
    if r.steered is not None:
        return (
            f"Safety assist: **turning {r.steered} to get out** · {numbers} · straight ahead "
            f"would take the chair closer than your runs say is safe, so it turns {r.steered} "
            f"on the spot toward the nearest way on ({h})"
        )
    if r.active:
        why = _why_cut(r.h, info.level, info.creep_speed)
        return f"Safety assist: **correcting** · {numbers} · {why}{way_out}"
    if behind and step.since_cut is not None and step.since_cut <= RECENT_CUT:
        return (
            f"Safety assist: **correcting** · {numbers} · the chair is getting back up to what "
            f"you ask after the assist cut it ({h}){way_out}"
        )
    if _at_top_speed(step, info.top_speed):
        return (
            f"Safety assist: on, at its top speed {info.top_speed:.2f} m/s, the fastest the "
            f"chair can stop from within what it reads ahead · {numbers} ({h})"
        )
    if same:
        return f"Safety assist: on, not correcting · {numbers} ({h})"
    if behind:
        return f"Safety assist: on · {numbers} · the chair is getting up to what you ask ({h})"
    return f"Safety assist: on · {numbers} · the chair is slowing to what you ask ({h})"


def _why_cut(h: float, level: float | None, creep_speed: float | None = None) -> str:
    """Why a feasible cut: the chair above the assist's level or already below it (and there,
    with a creep, let on slowly)."""
    if level is None or h >= level:
        kept = f"; the assist keeps h at {level:.2f} or more" if level is not None else ""
        return (
            f"as asked, the chair would get closer than your runs say is safe (h = {h:.2f}{kept})"
        )
    if creep_speed and h >= 0.0:
        return (
            f"the chair is getting closer than you like to be (h = {h:.2f}, under the assist's "
            f"level {level:.2f}): it lets the chair on slowly, at most {creep_speed:.2f} m/s "
            "toward what is near, and never as close as your runs say is unsafe"
        )
    return (
        f"the chair is closer than your runs say is safe (h = {h:.2f}, under the assist's level "
        f"{level:.2f}): it lets through only what takes it no closer"
    )


def _at_top_speed(step: ExecutedStep, top: float | None) -> bool:
    """The assist holds the chair at its top speed: asked faster, it applies that speed."""
    return top is not None and step.asked[0] > top and abs(step.done[0] - top) <= 1e-6


__all__ = [
    "ASSIST_READY",
    "HELD_SHARE",
    "KEEP_FORWARD",
    "NO_SAFE_RUN",
    "NO_WAY_OUT",
    "RECENT_CUT",
    "AssistInfo",
    "ExecutedStep",
    "assist_readout",
    "held",
    "way_out_words",
]
