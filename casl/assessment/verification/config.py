"""What :func:`casl.verify` is asked for (:class:`VerifyConfig`) and the names of what it finds:
the four statuses of a cell and the JSON document's format."""

from __future__ import annotations

import math
import os
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

VERIFICATION_FORMAT = "casl.verification/v1"
Status = Literal["certified", "violated", "unknown", "outside"]
STATUSES: tuple[Status, ...] = ("certified", "violated", "unknown", "outside")
CERTIFIED, VIOLATED, UNKNOWN, OUTSIDE = range(4)
MAX_THREADS = 4  # more gain little (the threads share the memory bus) and take a shared machine


class VerifyConfig(BaseModel):
    """The grid of :func:`casl.verify`. ``cell``: side of the top cells over ``(x, y)`` [m];
    ``min_cell``: the smallest side bisection goes to (default ``cell / 4``); ``headings``: cells
    over the heading at the top level; ``memory_mb``: refuse a grid needing more; ``threads``:
    how many threads decide the cells (numpy releases the interpreter's lock inside its array
    operations, so two threads on two cores take about 0.6 of one thread's time; ``None``: one
    per core, at most :data:`MAX_THREADS`). The result does not depend on it. ``backend``: the
    cells' arithmetic compiled or in numpy (:mod:`casl.core.backends`); the same cells to
    rounding."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    cell: float = Field(default=0.05, gt=0, description="top cell side over (x, y) [m]")
    min_cell: float | None = Field(
        default=None, gt=0, description="smallest cell side after bisection [m]; None: cell / 4"
    )
    headings: int = Field(default=16, ge=1, le=720, description="heading cells at the top level")
    memory_mb: float = Field(default=1500.0, gt=0, description="refuse grids needing more [MB]")
    threads: int | None = Field(
        default=None, ge=1, le=64, description="threads deciding the cells; None: one per core"
    )
    backend: Literal["auto", "compiled", "python"] = Field(
        default="auto", description="the cells in C or numpy (casl.core.backends); auto: C if built"
    )

    @model_validator(mode="after")
    def _refinement(self) -> VerifyConfig:
        if self.min_cell is not None and self.min_cell > self.cell:
            raise ValueError(f"min_cell {self.min_cell:g} must not exceed cell {self.cell:g}")
        return self

    @property
    def floor(self) -> float:
        """The floor grid's step [m]: a quarter of the cell (half of it when not bisected)."""
        return self.cell / 2 ** min(self.levels + 1, 2)

    @property
    def workers(self) -> int:
        """The threads that decide the cells: ``threads``, or one per core up to ``MAX_THREADS``."""
        if self.threads is not None:
            return self.threads
        return max(1, min(MAX_THREADS, _cores()))

    @property
    def levels(self) -> int:
        """How many bisections from ``cell`` down to ``min_cell``."""
        smallest = self.min_cell if self.min_cell is not None else self.cell / 4
        return max(0, math.ceil(math.log2(self.cell / smallest) - 1e-9))


def _cores() -> int:
    """The cores this process may run on (all the machine's where that is not known)."""
    if hasattr(os, "sched_getaffinity"):  # Linux: the affinity mask a container or taskset sets
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1
