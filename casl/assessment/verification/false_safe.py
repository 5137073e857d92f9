"""The false-safe floor: where ``h`` may call the chair safe while its footprint touches
something (:func:`_false_safe`), and its connected regions (:func:`_regions`).

A cell is flagged when some state of it might have ``h >= level`` at every learned point (it is not
``outside``) while the footprint (the disc of the chair's ``radius``) overlaps an obstacle or leaves
the floor (``World.clearance`` minus the cell's half-diagonal is below the radius: the clearance is
1-Lipschitz). Flags are refined by bisection to ``min_cell`` too; a flag may be a false alarm, never
a miss. The false-safe area is the floor area of the flagged cells.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from casl.assessment.verification.assist import _Assist, _learned
from casl.assessment.verification.backend import square_range
from casl.assessment.verification.config import VerifyConfig
from casl.assessment.verification.floor import Extremes, _Floor
from casl.assessment.verification.grid import _split
from casl.assessment.verification.result import Region
from casl.core.kernel import Array
from casl.data.world import World


def _false_safe(
    world: World,
    cfg: VerifyConfig,
    a: _Assist,
    mask: NDArray[np.bool_],
    lo: Array,
    size: Array,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The false-safe floor on the finest grid ``(nx 2^L, ny 2^L)``, and the flag of each leaf
    (lower corners ``lo``, sides ``size``), from the flagged finest cells (:func:`_flagged`:
    they need no leaf, so they are found beside the bisection)."""
    turning = _turning(a)
    return np.asarray(mask.any(axis=2)), _leaf_flags(mask, world, cfg, turning, lo, size)


def _turning(a: _Assist) -> bool:
    """Whether some learned point turns with the heading (a look-ahead point)."""
    return bool(np.any(_learned(a.pts).ahead != 0))


def _flagged(
    world: World, floor: _Floor, a: _Assist, cfg: VerifyConfig, radius: float
) -> NDArray[np.bool_]:
    """The flagged finest cells ``(nx 2^L, ny 2^L, nt 2^L)`` (one heading when no learned point
    turns with it, :func:`_turning` false).

    A cell may be false-safe when it is not provably outside and the footprint's clearance may be
    below the radius somewhere in it. Bisected to ``min_cell``; with learned points that turn with
    the heading (a look-ahead point) over the headings too."""
    xmin, xmax, ymin, ymax = world.bounds
    s, levels, nt = cfg.cell, cfg.levels, cfg.headings
    learned, turning = _learned(a.pts), _turning(a)
    nth = nt if turning else 1
    dth = 2 * np.pi / nth
    nx, ny = math.ceil((xmax - xmin) / s), math.ceil((ymax - ymin) / s)
    fine = 2**levels
    mask = np.zeros((nx * fine, ny * fine, nth * fine if turning else 1), bool)
    gi, gj, gt = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nth), indexing="ij")
    todo = np.column_stack(
        [xmin + s * gi.ravel(), ymin + s * gj.ravel(), -np.pi + dth * gt.ravel()]
    )
    side, width = s, dth
    extremes: Extremes = {}  # the floor's running extremes, shared by every level's sectors
    for level in range(levels + 1):
        if not len(todo):
            break
        # The footprint's test first (a few cells, by the obstacles and edges), then h's bound
        # for those alone.
        near = todo[_near(world, todo[:, :2] + side / 2, side / math.sqrt(2), radius)]
        if turning:  # the boxes turn with each cell's heading: one sector at a time
            hhi = np.empty((len(near), len(learned.ahead)))
            sector = np.floor((near[:, 2] + np.pi) / width + 0.5).astype(np.int64)
            order = np.argsort(sector, kind="stable")
            cuts = np.flatnonzero(np.diff(sector[order])) + 1
            for group in np.split(order, cuts):
                hhi[group] = square_range(floor, learned, near[group], side, width, extremes)
        else:
            hhi = square_range(floor, learned, near, side, width, extremes)
        flagged = near[(hhi >= a.level).all(axis=1)]
        if level == levels:
            step = s / fine
            i = np.floor((flagged[:, 0] - xmin) / step + 0.5).astype(np.int64)
            j = np.floor((flagged[:, 1] - ymin) / step + 0.5).astype(np.int64)
            k = (
                np.floor((flagged[:, 2] + np.pi) / width + 0.5).astype(np.int64)
                if turning
                else np.zeros(len(i), np.int64)
            )
            mask[i, j, k] = True
            break
        todo = _split(flagged, side, width)
        if not turning:
            todo = todo[::2]  # no heading to bisect
        side, width = side / 2, width / 2
    return mask


def _near(world: World, centre: Array, reach: float, radius: float) -> NDArray[np.bool_]:
    """Whether a footprint of ``radius`` within ``reach`` of each centre ``(n, 2)`` may overlap an
    obstacle or leave the floor (``World.clearance`` is 1-Lipschitz), computed once per run of
    equal centres (a cell's headings follow one another, and share its centre)."""
    if not len(centre):
        return np.zeros(0, bool)
    starts = np.flatnonzero(np.concatenate([[True], np.any(centre[1:] != centre[:-1], axis=1)]))
    runs = np.diff(np.append(starts, len(centre)))
    return np.repeat(world.clearance(centre[starts]) - reach < radius, runs)


def _leaf_flags(
    mask: NDArray[np.bool_],
    world: World,
    cfg: VerifyConfig,
    turning: bool,
    lo: Array,
    size: Array,
) -> NDArray[np.bool_]:
    """Each leaf's flag: any flagged finest cell within it (leaves are aligned on their level's
    grid), read off ``mask`` reduced by blocks of the leaf's size."""
    xmin, _, ymin, _ = world.bounds
    s, fine = cfg.cell, 2**cfg.levels
    dth = 2 * np.pi / (cfg.headings if turning else 1)
    flags = np.zeros(len(lo), bool)
    if not mask.any():  # no flagged cell: no flagged leaf
        return flags
    step = s / fine
    block = np.round(size[:, 0] / step).astype(np.int64)
    by_block = {1: mask}  # mask reduced by blocks of n finest cells a side (n a power of two)
    for n in np.unique(block).tolist():
        sel = block == n
        nk = n if turning else 1
        while n not in by_block:
            half = max(by_block)
            by_block[2 * half] = _coarser(by_block[half], turning)
        reduced = by_block[n]
        i = np.floor((lo[sel, 0] - xmin) / (n * step) + 0.5).astype(np.int64)
        j = np.floor((lo[sel, 1] - ymin) / (n * step) + 0.5).astype(np.int64)
        k = (
            np.floor((lo[sel, 2] + np.pi) / (nk * dth / fine) + 0.5).astype(np.int64)
            % reduced.shape[2]
            if turning
            else np.zeros(int(sel.sum()), np.int64)
        )
        flags[sel] = reduced[i, j, k]
    return flags


def _coarser(mask: NDArray[np.bool_], turning: bool) -> NDArray[np.bool_]:
    """``mask`` reduced by blocks of two cells a side (over the headings too if ``turning``):
    a block is flagged if any of its cells is."""
    out = mask[0::2, 0::2] | mask[1::2, 0::2] | mask[0::2, 1::2] | mask[1::2, 1::2]
    return out[:, :, 0::2] | out[:, :, 1::2] if turning else out


def _regions(
    mask: NDArray[np.bool_], xmin: float, ymin: float, step: float
) -> tuple[tuple[Region, ...], float]:
    """Connected false-safe regions, largest first, and their total area."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return (), 0.0
    found = ndimage.find_objects(labels)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    regions = [
        Region(
            (xmin + sl[0].start * step, ymin + sl[1].start * step),
            (xmin + sl[0].stop * step, ymin + sl[1].stop * step),
            float(sizes[i] * step * step),
        )
        for i, sl in enumerate(found)
    ]
    regions.sort(key=lambda r: -r.area)
    return tuple(regions), float(mask.sum() * step * step)
