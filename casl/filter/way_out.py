"""The way out, in plain words: which of the person's moves the assist lets through from here.

:func:`way_out` (also :meth:`casl.SafetyFilter.way_out`) answers "what can I do now?" for a
readout, e.g. "turn left to get out", where the chair is held (below the assist's level, or a
command being cut). It tries, in order, driving forward at the current heading, then turning
(left or right, the smaller turn first, a tie to the left) to the nearest heading from which
driving forward goes through the assist unchanged, then reversing: the first that passes names
the way out. Turning in place itself always passes (:class:`casl.FilterConfig` ``below_level``
"hold"), so a turn followed by forward is a move the person can make.

Only the unicycle (the wheelchair) has a way out to name; for other dynamics it is ``None``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from casl.filter.safety_filter import SafetyFilter

Move = Literal["forward", "left", "right", "reverse"]
WORDS: dict[Move, str] = {
    "forward": "drive forward to get out",
    "left": "turn left to get out",
    "right": "turn right to get out",
    "reverse": "back up to get out",
}
_HEADINGS = 36  # headings tried round the circle (every 10 degrees)


@dataclass(frozen=True)
class WayOut:
    """A move the assist lets through from a state: ``move``, the ``words`` a readout shows,
    the turn it takes first [rad, left positive; 0 for forward and reverse] and the command that
    then passes unchanged (``u``: speed, turn rate)."""

    move: Move
    words: str
    turn: float
    u: tuple[float, float]


def way_out(
    f: SafetyFilter, x: ArrayLike, *, speed: float | None = None, reverse: float | None = None
) -> WayOut | None:
    """The first move of the module docstring that ``f`` lets through unchanged at ``x`` (the
    chair at rest, the filter's own box): forward at ``speed`` (default half the filter's top
    forward speed), a turn then forward, or reversing at ``reverse`` (default half its fastest
    reverse). ``None``: none passes, or not a unicycle."""
    if f._sectors is None:
        return None
    state = np.asarray(x, dtype=float).reshape(3)
    ahead = 0.5 * float(f.u_max[0]) if speed is None else float(speed)
    back = 0.5 * float(f.u_min[0]) if reverse is None else -abs(float(reverse))
    if ahead > 0.0:
        steps = [0.0]
        for k in range(1, _HEADINGS // 2 + 1):
            steps += [k * 2 * math.pi / _HEADINGS, -k * 2 * math.pi / _HEADINGS]
        for turn in steps:
            heading = state[2] + turn
            if _passes(f, (state[0], state[1], heading), (ahead, 0.0)):
                move: Move = "forward" if turn == 0.0 else "left" if turn > 0.0 else "right"
                return WayOut(move, WORDS[move], turn, (ahead, 0.0))
    if back < 0.0 and _passes(f, state, (back, 0.0)):
        return WayOut("reverse", WORDS["reverse"], 0.0, (back, 0.0))
    return None


def _passes(
    f: SafetyFilter, x: tuple[float, float, float] | ArrayLike, u: tuple[float, float]
) -> bool:
    """Whether ``f``'s step lets ``u`` through unchanged at ``x`` (its QP alone: a held step's
    turn toward the way out, :attr:`casl.FilterConfig.steer_when_held`, asks this module)."""
    result = f._step(np.asarray(x, dtype=float), np.asarray(u, dtype=float))
    return bool(result.feasible and not result.active)


__all__ = ["WORDS", "Move", "WayOut", "way_out"]
