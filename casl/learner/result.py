"""What a fit gives back: the model, the credit assignment, and how the solve went."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from casl.core.kernel import Array
from casl.core.margin_model import MarginModel, on_floor
from casl.core.model import SafetyModel
from casl.learner.config import FitConfig
from casl.learner.margins import MarginProgram
from casl.learner.program import SafetyProgram
from casl.learner.solver import Solution


@dataclass(frozen=True)
class CreditAssignment:
    """The blame of every failure sample, in the dataset's order of failed runs and samples.

    A sample is read at its leading barrier points; it is blamed when ``h < 0`` at any of them
    (``h`` here is the least over them). ``contact_h`` is ``h`` at each failed run's contact."""

    demonstration_ids: tuple[str, ...]
    demonstration: NDArray[np.int64]  # index into demonstration_ids, per sample
    sample: NDArray[np.int64]  # sample index within its run
    points: Array  # (k, 2) the leading point of least h of each sample
    slack: Array  # xi of the row that point was merged into
    h: Array  # least h over the sample's leading points
    contact_points: Array  # (f, 2) one per failed run
    contact_h: Array  # (f,)
    worlds: tuple[str | None, ...] = ()  # the world of each failed run (margins fits), or ()

    def in_world(self, world: str) -> NDArray[np.bool_]:
        """Mask of the samples of failed runs driven in ``world`` (all, if no run names one)."""
        if not self.worlds:
            return np.ones(len(self.h), dtype=bool)
        runs = np.array([w == world for w in self.worlds], dtype=bool)
        return runs[self.demonstration] if len(self.demonstration) else np.zeros(0, bool)

    def contacts_in_world(self, world: str) -> NDArray[np.bool_]:
        """Mask of the failed runs (contacts) driven in ``world`` (all, if no run names one)."""
        if not self.worlds:
            return np.ones(len(self.contact_h), dtype=bool)
        return np.array([w == world for w in self.worlds], dtype=bool)

    @property
    def blamed(self) -> NDArray[np.bool_]:
        """Samples the fit assigns to the unsafe set (``h < 0``)."""
        return self.h < 0

    @property
    def exonerated(self) -> NDArray[np.bool_]:
        return ~self.blamed

    @property
    def contacts_blamed(self) -> NDArray[np.bool_]:
        """Whether each failed run's contact came out unsafe (``h < 0``). The contact's exact
        penalty makes it so wherever some ``h`` can; :attr:`FitResult.contacts_missed` lists
        the runs where none could."""
        return self.contact_h < 0

    def of(self, demonstration_id: str) -> NDArray[np.bool_]:
        """Mask of one failed run's samples."""
        return self.demonstration == self.demonstration_ids.index(demonstration_id)

    def summary(self) -> dict[str, int]:
        return {
            "failure_samples": int(self.h.size),
            "blamed": int(np.sum(self.blamed)),
            "contacts": int(self.contact_h.size),
            "contacts_blamed": int(np.sum(self.contacts_blamed)),
        }


@dataclass(frozen=True)
class FitResult:
    """A fitted model, its credit assignment, and the program and solution it came from."""

    model: SafetyModel | MarginModel
    credit: CreditAssignment
    config: FitConfig
    program: SafetyProgram | MarginProgram
    solution: Solution

    @property
    def contacts_missed(self) -> tuple[str, ...]:
        """Failed runs whose contact still came out at ``h >= 0``."""
        c = self.credit
        return tuple(
            i for i, ok in zip(c.demonstration_ids, c.contacts_blamed, strict=True) if not ok
        )

    @property
    def status(self) -> str:
        return self.solution.status

    @property
    def objective(self) -> float:
        return self.solution.objective

    @property
    def build_time(self) -> float:
        """[s] assembling the program."""
        return self.program.build_time

    @property
    def solve_time(self) -> float:
        """[s] in Clarabel."""
        return self.solution.solve_time

    @property
    def residuals(self) -> dict[str, float]:
        """Clarabel's primal and dual residuals, and the worst violation of ``A z <= b``."""
        p = self.program
        violation = float(np.max(p.A @ self.solution.z - p.b, initial=0.0))
        return {
            "primal": self.solution.primal_residual,
            "dual": self.solution.dual_residual,
            "max_violation": violation,
        }

    @property
    def n_samples(self) -> int:
        return self.program.n_samples

    @property
    def n_constraints(self) -> int:
        return self.program.n_constraints

    @property
    def n_centers(self) -> int:
        return int(self.model.centers.shape[0])

    def floor_model(self, world: Any | None = None) -> SafetyModel:
        """The positional model on ``world``'s floor (:func:`casl.core.margin_model.on_floor`): the
        model itself for a floor fit."""
        return on_floor(self.model, world)


__all__ = ["CreditAssignment", "FitResult"]
