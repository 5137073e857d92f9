"""The state cells' geometry: the range of a heading interval's cosine and a cell's eight
children."""

from __future__ import annotations

import numpy as np

from casl.core.kernel import Array


def _angle_range(t0: Array, t1: Array, phase: float) -> tuple[Array, Array]:
    """``min`` and ``max`` of ``cos(t - phase)`` over ``[t0, t1]``."""
    a0, a1 = t0 - phase, t1 - phase
    c0, c1 = np.cos(a0), np.cos(a1)
    lo, hi = np.minimum(c0, c1), np.maximum(c0, c1)
    two_pi = 2 * np.pi
    top = two_pi * np.floor(a1 / two_pi) >= a0  # some 2 pi n inside
    bottom = two_pi * np.floor((a1 - np.pi) / two_pi) + np.pi >= a0
    return np.where(bottom, -1.0, lo), np.where(top, 1.0, hi)


def _split(lo: Array, side: float, width: float) -> Array:
    """The eight children of each cell (bisected in x, y and heading)."""
    half = np.array(
        [
            [i * side / 2, j * side / 2, k * width / 2]
            for i in (0, 1)
            for j in (0, 1)
            for k in (0, 1)
        ]
    )
    return (lo[:, None, :] + half[None]).reshape(-1, 3)
