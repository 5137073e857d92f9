"""The assist being verified, as the bounds read it: the barrier points of the chair, the filter's
settings, the candidate inputs and how far the filter's cut-off sums may lie from ``h``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from casl.core.kernel import Array
from casl.core.local_kernel import CUTOFF
from casl.core.model import SafetyModel


@dataclass
class _Points:
    """The assist's barrier points: ``ahead (K,)`` [m], ``rims (K, 2)``, flags ``learned``,
    ``rear``."""

    ahead: Array
    rims: Array
    learned: NDArray[np.bool_]
    rear: NDArray[np.bool_]


@dataclass
class _Assist:
    """The filter's settings, the candidate inputs and the points."""

    alpha: float
    level: float
    u_min: Array
    u_max: Array
    pts: _Points
    candidates: Array  # (U, 2)
    tail: float = 0.0  # >= |h - the filter's h| and |grad h - the filter's|: its cut-off sums
    recovery: float | None = None  # the gain below the level (None: alpha, a linear class-K)

    @property
    def gains(self) -> tuple[float, ...]:
        """The slopes of ``phi``: ``alpha`` above the level, ``recovery`` below (one if equal)."""
        if self.recovery is None or self.recovery == self.alpha:
            return (self.alpha,)
        return (self.alpha, self.recovery)

    def phi(self, s: Array) -> Array:
        """The filter's extended class-K function ``phi(s)``: ``alpha s`` for ``s >= 0``, else
        ``recovery s`` (:class:`casl.FilterConfig`)."""
        below = self.alpha if self.recovery is None else self.recovery
        return np.where(s >= 0, self.alpha * s, below * s)


def _candidates(u_min: Array, u_max: Array) -> Array:
    """Inputs of the box to try: each input at its bounds, half of them and zero (the chair
    reversing, stopping or driving on slowly, turning either way or not), 25 in all."""
    axes = [
        np.unique(np.clip([lo, lo / 2, 0.0, hi / 2, hi], lo, hi))
        for lo, hi in zip(u_min.tolist(), u_max.tolist(), strict=True)
    ]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)


def _tail(model: SafetyModel) -> float:
    """A bound of how far the filter's ``h`` and ``grad h`` may lie from the model's: it sums only
    the centres within ``CUTOFF`` widths of every barrier point (``casl.core.local_kernel``), and a
    centre farther adds at most ``|theta_i| exp(-CUTOFF^2 / 2)`` to ``h``, ``CUTOFF / sigma_i``
    times that to ``|grad h|``."""
    cut = CUTOFF
    scale = np.maximum(1.0, cut / model.kernel_widths)
    return float(np.sum(np.abs(model.theta) * scale) * math.exp(-cut * cut / 2))


def _learned(pts: _Points) -> _Points:
    """The learned points alone (those ``S`` is defined on)."""
    m = pts.learned
    return _Points(
        pts.ahead[m], pts.rims[m], np.ones(int(m.sum()), bool), np.zeros(int(m.sum()), bool)
    )
