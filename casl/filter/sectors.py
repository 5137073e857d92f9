"""The unicycle's barrier points in use at each heading, as tables built once per interval of
headings (:class:`_HeadingSectors`), so that a filter step finds its points by one bisection.

A rear point (:class:`casl.core.barrier.BarrierPoints`' ``rear``) guards reversing only: the filter
uses it only while its rim lies behind the heading, the half where reversing could take it into
lower ``h``. With ``front`` (``FilterConfig.front_level``), the same rim points while they lie
ahead of the heading are *front* points: the chair's own front rim, which guards driving forward
at a lower level (:class:`casl.filter.FilterConfig`).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from casl.core.barrier import BarrierPoints
from casl.core.errors import InvalidConfig
from casl.core.kernel import Array
from casl.core.local_kernel import FootprintPoints, LocalKernel

CARRIED, REAR, FRONT = 0, 1, 2  # a point's kind in a sector (what casl.filter._step reads)


class _HeadingSectors:
    """The unicycle's barrier points as rim offsets and look-ahead distances, for each heading.

    A point with ``rear`` set is used as a rear point only while its rim lies behind the heading
    (``rim . (cos, sin) < 0``); with ``front``, as a front point while it does not. That split
    changes only where the heading crosses a rim's angle plus or minus a right angle, so one
    table per interval between those angles is built once and looked up with a bisection at each
    step (on a crossing itself, the interval after it)."""

    def __init__(self, points: BarrierPoints, kernel: LocalKernel, *, front: bool = False):
        if np.any(points.anchors[:, 1] != 0):
            raise InvalidConfig(
                "the unicycle's barrier anchors must lie on its axis (forward only)"
            )
        self._rims, self._ahead, self._rear = points.rims, points.anchors[:, 0], points.rear_flags
        self._front = front
        angle = np.arctan2(self._rims[self._rear, 1], self._rims[self._rear, 0])
        cuts = np.unique(
            np.round(np.concatenate([angle + np.pi / 2, angle - np.pi / 2]) % (2 * np.pi), 12)
        )
        self._cuts = cuts.tolist()
        edges = [*self._cuts, (self._cuts[0] if self._cuts else 0.0) + 2 * np.pi]
        starts = [edges[-1] - 2 * np.pi, *self._cuts]  # interval i runs from starts[i] to edges[i]
        self._tables = [
            self._table(0.5 * (lo + hi), kernel) for lo, hi in zip(starts, edges, strict=True)
        ]

    def _table(self, th: float, kernel: LocalKernel) -> _Sector:
        behind = self._rims @ (math.cos(th), math.sin(th)) < 0.0
        kind = np.where(self._rear, np.where(behind, REAR, FRONT), CARRIED)
        use = ~self._rear | behind | self._front
        return _Sector(kernel.footprint(self._ahead[use], self._rims[use]), kind[use].tolist())

    def parts(self) -> tuple[list[tuple[int, Array, Array, Array, bytes]], list[float]]:
        """Each sector's ``(K, ahead, rims x, rims y, kinds)`` and the cuts between them:
        what :mod:`casl.filter._step` reads."""
        sectors = [
            (
                len(t.points.ahead),
                np.ascontiguousarray(t.points.ahead, dtype=np.float64),
                np.ascontiguousarray(t.points.rims[:, 0], dtype=np.float64),
                np.ascontiguousarray(t.points.rims[:, 1], dtype=np.float64),
                bytes(t.kinds),
            )
            for t in self._tables
        ]
        return sectors, list(self._cuts)

    def at(self, th: float) -> _Sector:
        """The points in use at heading ``th``."""
        return self._tables[bisect.bisect_right(self._cuts, th % (2 * math.pi)) % len(self._tables)]


@dataclass(frozen=True, eq=False)
class _Sector:
    """The barrier points in use over one interval of headings, laid out for the kernel
    (:meth:`casl.core.local_kernel.LocalKernel.footprint_rows`), and each one's kind
    (``CARRIED``, ``REAR`` or ``FRONT``)."""

    points: FootprintPoints
    kinds: list[int]

    @property
    def rear_list(self) -> list[bool]:
        """Which of the points are rear points."""
        return [k == REAR for k in self.kinds]
