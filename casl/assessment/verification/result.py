"""What :func:`casl.verify` returns: the cells with their statuses and false-safe flags
(:class:`Verification`), its summary in figures and words, the floor raster the app draws and
the ``casl.verification/v1`` document."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from casl.assessment.verification.config import (
    OUTSIDE,
    STATUSES,
    UNKNOWN,
    VERIFICATION_FORMAT,
    VIOLATED,
    Status,
    VerifyConfig,
)
from casl.assessment.verification.margins import Margins
from casl.core.kernel import Array


@dataclass(frozen=True)
class Region:
    """One connected false-safe region of the floor: its bounding box and area."""

    lo: tuple[float, float]
    hi: tuple[float, float]
    area: float  # [m^2]


@dataclass(frozen=True, eq=False)
class Verification:
    """The cells of :func:`casl.verify` (leaves of the bisection) and what was found.

    ``lo``, ``hi``: ``(N, 3)`` corners in state coordinates ``(x, y, heading)``; ``status``:
    ``(N,)`` indices into :data:`STATUSES`; ``false_safe``: ``(N,)``; ``witness``: ``(N, 3)``, the
    sampled state of a ``violated`` cell (NaN for the others)."""

    world: str
    lo: Array
    hi: Array
    status: NDArray[np.int8]
    false_safe: NDArray[np.bool_]
    witness: Array
    false_safe_area: float
    regions: tuple[Region, ...]
    alpha: float
    level: float
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    config: VerifyConfig
    seconds: float
    floor_mask: NDArray[np.bool_]  # (nx, ny) false-safe floor at the finest cell, from (xmin, ymin)
    origin: tuple[float, float]
    margins: Margins | None = None
    recovery: float | None = None  # the filter's gain below the level (None: alpha)

    @property
    def volume(self) -> Array:
        """Each cell's volume in state space [m^2 rad]."""
        return np.prod(self.hi - self.lo, axis=1)

    def share(self, status: Status = "certified") -> float:
        """The share of the cells not ``outside`` (by volume) that have ``status``."""
        vol = self.volume
        inside = self.status != OUTSIDE
        total = float(vol[inside].sum())
        return float(vol[self.status == STATUSES.index(status)].sum()) / total if total else 0.0

    def counts(self) -> dict[str, int]:
        return {s: int(np.sum(self.status == i)) for i, s in enumerate(STATUSES)}

    def summary(self) -> dict[str, Any]:
        """The figures the CLI prints (and the JSON's ``summary``)."""
        v = np.flatnonzero(self.status == VIOLATED)
        return {
            "world": self.world,
            "certified_share": self.share("certified"),
            "violated_share": self.share("violated"),
            "unknown_share": self.share("unknown"),
            "cells": self.counts(),
            "false_safe_area_m2": self.false_safe_area,
            "false_safe_regions": [
                {"lo": list(r.lo), "hi": list(r.hi), "area_m2": r.area} for r in self.regions
            ],
            "first_violation": self.witness[v[0]].tolist() if len(v) else None,
            "assist": {
                "alpha": self.alpha,
                "recovery": self.alpha if self.recovery is None else self.recovery,
                "level": self.level,
                "u_min": list(self.u_min),
                "u_max": list(self.u_max),
            },
            "grid": {
                "cell": self.config.cell,
                "min_cell": self.config.cell / 2**self.config.levels,
                "headings": self.config.headings,
            },
            "seconds": self.seconds,
            "margins": None if self.margins is None else self.margins.summary(),
        }

    def describe(self) -> str:
        """The summary in words (the CLI's and the app's)."""
        s = self.summary()
        c = s["cells"]
        lines = [
            f"certified {100 * s['certified_share']:.1f} % of {{h >= {self.level:g}}} "
            f"(violated {100 * s['violated_share']:.1f} %, unknown {100 * s['unknown_share']:.1f} %; "
            f"{c['certified']} certified, {c['violated']} violated, {c['unknown']} unknown cells)",
            f"false-safe area {self.false_safe_area:.3f} m^2"
            + (
                " at "
                + ", ".join(
                    f"x {r.lo[0]:.2f}-{r.hi[0]:.2f} y {r.lo[1]:.2f}-{r.hi[1]:.2f} ({r.area:.3f} m^2)"
                    for r in self.regions[:3]
                )
                + (f" and {len(self.regions) - 3} more" if len(self.regions) > 3 else "")
                if self.regions
                else ""
            ),
        ]
        if self.margins is not None:
            lines.append(self.margins.describe())
        return "\n".join(lines)

    @property
    def step(self) -> float:
        """The finest cell side [m] (``min_cell``)."""
        return self.config.cell / 2**self.config.levels

    def floor_raster(self) -> NDArray[np.int8]:
        """What to draw on the floor, per finest cell ``[i, j]`` from ``origin``: 0 nothing, 1 some
        heading unknown, 2 some heading violated, 3 false-safe (the worst of them)."""
        n = np.round((self.hi[:, 0] - self.lo[:, 0]) / self.step).astype(np.int64)
        nx, ny = (int(k) for k in self.floor_mask.shape)
        out = np.zeros((nx, ny), np.int8)
        severity = np.zeros(len(self.lo), np.int8)
        severity[self.status == UNKNOWN] = 1
        severity[self.status == VIOLATED] = 2
        for size in np.unique(n[severity > 0]).tolist():
            sel = (n == size) & (severity > 0)
            coarse = np.zeros((nx // size, ny // size), np.int8)
            i = np.floor((self.lo[sel, 0] - self.origin[0]) / (size * self.step) + 0.5)
            j = np.floor((self.lo[sel, 1] - self.origin[1]) / (size * self.step) + 0.5)
            np.maximum.at(coarse, (i.astype(np.int64), j.astype(np.int64)), severity[sel])
            np.maximum(out, np.kron(coarse, np.ones((size, size), np.int8)), out=out)
        out[self.floor_mask] = 3
        return out

    def merged(self) -> tuple[Array, Array, NDArray[np.int8], NDArray[np.bool_], Array]:
        """The cells with siblings of one status and flag merged back into their parent, level
        by level, and a top cell's headings into one cell when all agree (violated cells, which
        carry a witness, stay as they are): ``(lo, hi, status, false_safe, witness)``."""
        cfg = self.config
        top = np.array([cfg.cell, cfg.cell, 2 * np.pi / cfg.headings])
        size = self.hi - self.lo
        level = np.round(np.log2(top[0] / size[:, 0])).astype(np.int64)
        origin = np.array([self.origin[0], self.origin[1], -np.pi])
        lo, st, fs, wit = self.lo, self.status, self.false_safe, self.witness
        for lev in range(int(level.max(initial=0)), 0, -1):
            step = top / 2.0**lev
            at = np.flatnonzero((level == lev) & (st != VIOLATED))
            idx = np.floor((lo[at] - origin) / step + 0.5).astype(np.int64)
            parent = idx // 2
            full, first = _full_groups(np.column_stack([parent, st[at], fs[at]]), 8)
            keep = np.ones(len(lo), bool)
            keep[at[full & ~first]] = False
            lo = lo.copy()
            lo[at[full & first]] = origin + parent[full & first] * 2 * step
            level = level.copy()
            level[at[full & first]] = lev - 1
            lo, st, fs, wit, level = lo[keep], st[keep], fs[keep], wit[keep], level[keep]
        hi = lo + top / 2.0 ** level[:, None]
        # A top cell whose every heading agrees: one cell over all headings.
        at = np.flatnonzero((level == 0) & (st != VIOLATED))
        idx = np.floor((lo[at, :2] - origin[:2]) / top[:2] + 0.5).astype(np.int64)
        full, first = _full_groups(np.column_stack([idx, st[at], fs[at]]), cfg.headings)
        keep = np.ones(len(lo), bool)
        keep[at[full & ~first]] = False
        lo, hi = lo.copy(), hi.copy()
        lo[at[full & first], 2], hi[at[full & first], 2] = -np.pi, np.pi
        return lo[keep], hi[keep], st[keep], fs[keep], wit[keep]

    def to_json_dict(self) -> dict[str, Any]:
        """The ``casl.verification/v1`` document: the summary and the cells (:meth:`merged`)."""
        cells = []
        for lo, hi, st, fs, w in zip(*(a.tolist() for a in self.merged()), strict=True):
            cell: dict[str, Any] = {"lo": lo, "hi": hi, "status": STATUSES[st], "false_safe": fs}
            if st == VIOLATED:
                cell["witness"] = w
            cells.append(cell)
        return {"format": VERIFICATION_FORMAT, "summary": self.summary(), "cells": cells}


def _full_groups(key: NDArray[np.int64], size: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """For rows grouped by equal ``key``: whether each row's group has ``size`` rows (all the
    parts of a cell, to merge), and whether the row is its group's first (the one kept)."""
    _, group, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    full = count[group.reshape(-1)] == size
    first = np.zeros(len(key), bool)
    _, firsts = np.unique(group.reshape(-1), return_index=True)
    first[firsts] = True
    return full, first
