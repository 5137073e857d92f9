"""What a fit gives back: the model, the credit assignment, and how the solve went."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from casl.kernel import Array
from casl.learner.config import FitConfig
from casl.learner.program import SafetyProgram
from casl.learner.solver import Solution
from casl.model import SafetyModel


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

    @property
    def blamed(self) -> NDArray[np.bool_]:
        """Samples the fit assigns to the unsafe set (``h < 0``)."""
        return self.h < 0

    @property
    def exonerated(self) -> NDArray[np.bool_]:
        return ~self.blamed

    @property
    def contacts_blamed(self) -> NDArray[np.bool_]:
        """Whether each failed run's contact came out unsafe (``h < 0``): always, by design."""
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

    model: SafetyModel
    credit: CreditAssignment
    config: FitConfig
    program: SafetyProgram
    solution: Solution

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


__all__ = ["CreditAssignment", "FitResult"]
