"""The figures wheelchair shared-control studies report of an assisted run.

Per step the user asks for ``u_nominal = (v, omega)`` and the assist applies ``u``:

* **corrected share**: the share of steps in which the assist changed the command;
* **agreement**: ``1 - |angle between u_nominal and u| / pi`` averaged over the steps in which the
  user asked for something, as EPFL's Qolo evaluation defines it (1: the chair did what was
  asked; 0: the opposite). Where the assist stopped the chair outright (``u = 0`` for a non-zero
  ask) the angle is undefined and counts as a right angle (agreement 0.5);
* **mean correction**: the mean of ``|u - u_nominal|`` over all steps;
* **time to goal** against the same run unassisted (:mod:`casl.assessment.evaluation`).

:class:`SharedControlTally` accumulates them step by step (the app's driving loop, the
evaluation), in constant memory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

_STILL = 1e-9  # |u| below this: no command


@dataclass(frozen=True)
class SharedControlFigures:
    """The figures of one run or of many (module docstring)."""

    steps: int
    corrected_share: float
    agreement: float | None  # None: the user never asked for anything
    mean_correction: float


class SharedControlTally:
    """Add one step at a time; :meth:`figures` at any moment."""

    def __init__(self) -> None:
        self.steps = 0
        self.corrected = 0
        self._asked = 0
        self._agreement = 0.0
        self._correction = 0.0

    def add(self, u_nominal: ArrayLike, u: ArrayLike, *, corrected: bool) -> None:
        """One step: what was asked, what was applied, and whether the assist changed it."""
        a0, a1 = np.asarray(u_nominal, dtype=float).reshape(2).tolist()
        b0, b1 = np.asarray(u, dtype=float).reshape(2).tolist()
        self.steps += 1
        self.corrected += bool(corrected)
        self._correction += math.hypot(b0 - a0, b1 - a1)
        asked, applied = math.hypot(a0, a1), math.hypot(b0, b1)
        if asked > _STILL:
            self._asked += 1
            if (a0, a1) == (b0, b1):
                self._agreement += 1.0
            elif applied > _STILL:
                angle = abs(math.atan2(a0 * b1 - a1 * b0, a0 * b0 + a1 * b1))
                self._agreement += 1.0 - angle / math.pi
            else:
                self._agreement += 0.5

    def merge(self, other: SharedControlTally) -> None:
        """Add the steps of another tally (e.g. of another episode)."""
        self.steps += other.steps
        self.corrected += other.corrected
        self._asked += other._asked
        self._agreement += other._agreement
        self._correction += other._correction

    def figures(self) -> SharedControlFigures:
        n = max(self.steps, 1)
        return SharedControlFigures(
            steps=self.steps,
            corrected_share=self.corrected / n,
            agreement=self._agreement / self._asked if self._asked else None,
            mean_correction=self._correction / n,
        )


__all__ = ["SharedControlFigures", "SharedControlTally"]
