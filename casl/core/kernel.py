"""Gaussian RBF features of the safety value function, and where to put their centres.

``h(p) = sum_i theta_i phi_i(p) + b`` with ``phi_i(p) = exp(-|p - c_i|^2 / (2 sigma_i^2))``.
Every function takes one width ``sigma`` for all centres or one per centre (``(c,)``): the learner
adds a few narrow centres where a contact lies close to safe evidence, on top of the main lattice.

Centres: one per sample (the paper's choice) makes the kernel matrix numerically singular (two
samples 2 cm apart give two almost equal columns) and the program grows with the sampling rate.
Instead the centres sit on a square lattice of spacing ``spacing * sigma`` covering the visited
region plus a margin, keeping the lattice nodes within about ``reach * sigma`` of a sample (see
:func:`lattice_centers` for the exact rule). At a spacing
of one sigma the Gram matrix of the lattice is well conditioned (its smallest eigenvalue is bounded
away from zero independently of the data), the number of centres grows with the *area* visited,
not with the number of samples, and the margin keeps ``h`` flexible just outside the data, where the
barrier condition must still be met.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

Array = NDArray[np.float64]


def row_blocks(n: int, size: int) -> list[slice]:
    """``n`` rows in consecutive blocks of at most ``size``: kernel matrices a block of points at
    a time, in bounded memory."""
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _sq_dist(p: Array, centers: Array) -> Array:
    return (
        np.sum(p * p, axis=1)[:, None]
        - 2.0 * (p @ centers.T)
        + np.sum(centers * centers, axis=1)[None, :]
    ).clip(min=0.0)


Widths = float | Array  # one sigma, or one per centre (c,)


def rbf_features(points: ArrayLike, centers: ArrayLike, sigma: Widths) -> Array:
    """``phi_i(p_k)``: ``(k, c)`` for points ``(k, d)`` and centres ``(c, d)``."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    c = np.asarray(centers, dtype=float)
    s = np.asarray(sigma, dtype=float)
    return np.exp(_sq_dist(p, c) / (-2.0 * s * s))


def rbf_directional(
    points: ArrayLike, directions: ArrayLike, centers: ArrayLike, sigma: Widths
) -> Array:
    """``grad phi_i(p_k) . v_k``: ``(k, c)``; the rows of the barrier condition's Lie derivative."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    v = np.atleast_2d(np.asarray(directions, dtype=float))
    c = np.asarray(centers, dtype=float)
    s = np.asarray(sigma, dtype=float)
    phi = rbf_features(p, c, s)
    # grad phi_i(p) = phi_i(p) (c_i - p) / sigma_i^2
    proj = (v @ c.T) - np.sum(v * p, axis=1)[:, None]
    return phi * proj / (s * s)


def rbf_pairs(
    points: Array, centers: Array, sigma: Array, floor: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], Array]:
    """``(k, i, phi_i(p_k))`` of every pair with ``phi_i(p_k) >= floor``, from the pairs within
    the widest width's reach of ``floor`` (a k-d tree, no points x centres matrix)."""
    reach = float(np.max(sigma)) * math.sqrt(2.0 * math.log(1.0 / floor))
    near = cKDTree(points).sparse_distance_matrix(cKDTree(centers), reach, output_type="ndarray")
    k, i, dist = near["i"], near["j"], near["v"]
    s = sigma[i]
    value = np.exp(dist * dist / (-2.0 * s * s))
    keep = value >= floor
    return k[keep], i[keep], value[keep]


def rbf_features_sparse(
    points: ArrayLike, centers: ArrayLike, sigma: Widths, *, floor: float
) -> sp.csr_matrix:
    """:func:`rbf_features` with the entries below ``floor`` left out, built sparse: ``(k, c)``.
    The same matrix as thresholding the dense one, at a cost that grows with the pairs kept."""
    c = np.atleast_2d(np.asarray(centers, dtype=float))
    p = np.atleast_2d(np.asarray(points, dtype=float)).reshape(-1, c.shape[1])
    s = np.broadcast_to(np.asarray(sigma, dtype=float), (len(c),))
    if len(p) == 0 or len(c) == 0:
        return sp.csr_matrix((len(p), len(c)))
    k, i, value = rbf_pairs(p, c, s, floor)
    return sp.csr_matrix((value, (k, i)), shape=(len(p), len(c)))


def rbf_gram(centers: ArrayLike, sigma: Widths) -> Array:
    """The Gram matrix ``K_ij = phi_i(c_j)`` of centres of one width: ``(c, c)``.

    With one width per centre, the block-diagonal Gram of each width's centres: ``theta' K
    theta`` is then the sum of the squared RKHS norms of the kernel parts of each width, an upper
    bound of the norm of their sum (and a convex one)."""
    c = np.asarray(centers, dtype=float)
    s = np.broadcast_to(np.asarray(sigma, dtype=float), (len(c),))
    gram = rbf_features(c, c, s)
    return np.where(s[:, None] == s[None, :], gram, 0.0)


def suggest_sigma(points: ArrayLike, *, fraction: float = 1.0 / 12.0) -> float:
    """A width from the data alone: ``fraction`` of the larger side of the points' bounding box.

    Scale-free, so the same default serves the unit-square paper scenario (sigma ~ 0.08) and a room
    measured in metres (sigma ~ extent / 12); pass ``sigma`` explicitly where the obstacles are much
    smaller than the room.
    """
    p = np.asarray(points, dtype=float)
    extent = float(np.max(np.ptp(p, axis=0))) if len(p) else 0.0
    if not np.isfinite(extent) or extent <= 0:
        return 1.0
    return extent * fraction


def lattice_centers(
    points: ArrayLike,
    sigma: float,
    *,
    spacing: float = 1.0,
    margin: float = 2.0,
    reach: float = 2.5,
) -> Array:
    """Nodes of a square lattice of step ``spacing * sigma`` near the points: ``(c, 2)``.

    The lattice spans the points' bounding box grown by ``margin * sigma``. Nearness is decided on
    the lattice itself (no points x nodes matrix): each point marks its nearest node, and a node
    is kept when it lies within ``(reach + spacing) * sigma`` of a marked node. So every node
    within ``reach * sigma`` of a point is kept, and none farther than about ``(reach + 1.71
    spacing) * sigma`` (``1 + sqrt(2) / 2`` steps of rounding).
    """
    p = np.asarray(points, dtype=float)
    step = spacing * sigma
    lo = p.min(axis=0) - margin * sigma
    hi = p.max(axis=0) + margin * sigma
    nx, ny = (np.floor((hi - lo) / step).astype(int) + 1).tolist()
    gx = lo[0] + step * np.arange(nx)
    gy = lo[1] + step * np.arange(ny)
    grid = np.stack(np.meshgrid(gx, gy, indexing="xy"), axis=-1).reshape(-1, 2)
    near = _near_any(grid, p, reach * sigma, step)
    return grid[near]


def occupied_centers(points: ArrayLike, sigma: float, *, spacing: float = 1.0) -> Array:
    """The centre of every cell of a lattice of step ``spacing * sigma`` that holds a point:
    ``(c, d)``, in any dimension ``d``.

    Beyond the plane a bounding-box lattice grows as ``(extent / sigma)^d`` and its dilation by
    a ball of ``reach`` widths holds thousands of nodes per sample (about 9,500 in 6-D), so there
    the centres lie only where data is: at most one per point, whatever ``d``. Cells are those of
    the lattice through the origin, so the same data always gives the same centres."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    step = spacing * sigma
    cells = np.unique(np.floor(p / step).astype(np.int64), axis=0)
    return (cells + 0.5) * step


def tensor_grids(
    centers: Array, theta: Array, widths: Array
) -> list[tuple[float, Array, Array, Array]] | None:
    """Each width's centres on the grid of their own coordinates, as the learner's lattices lie:
    ``(sigma, X, Y, Theta)`` with the distinct columns ``X``, rows ``Y`` and ``Theta[a, b]`` the
    weight of the centre at ``(X_a, Y_b)`` (0 where there is none), so that the width's part of
    ``h`` is ``e_x Theta e_y'`` with one exponential per column and row. ``None`` if two centres
    of one width share a place. Whether the grid is worth it (scattered centres make it as wide
    as they are many) is the caller's to judge."""
    grids = []
    for sigma in np.unique(widths).tolist():
        group = np.flatnonzero(widths == sigma)
        xs, ia = np.unique(centers[group, 0], return_inverse=True)
        ys, ib = np.unique(centers[group, 1], return_inverse=True)
        if len(np.unique(ia * len(ys) + ib)) != len(group):
            return None
        grid = np.zeros((len(xs), len(ys)))
        grid[ia, ib] = theta[group]
        grids.append((sigma, xs, ys, grid))
    return grids


def _near_any(grid: Array, points: Array, radius: float, step: float) -> NDArray[np.bool_]:
    """Which grid nodes lie within ``radius + step`` of the node nearest some point: the
    occupied nodes dilated by a disc (:func:`scipy.ndimage.binary_dilation`)."""
    lo = grid.min(axis=0)
    shape = (np.round((grid.max(axis=0) - lo) / step).astype(int) + 1)[::-1]  # (ny, nx)
    occupied = np.zeros(shape, dtype=bool)
    cells = np.round((points - lo) / step).astype(int)
    cells = np.clip(cells, 0, shape[::-1] - 1)
    occupied[cells[:, 1], cells[:, 0]] = True
    r = int(np.ceil(radius / step))
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = (dx * dx + dy * dy) * step * step <= (radius + step) ** 2
    grown = ndimage.binary_dilation(occupied, structure=disc)
    gi = np.round((grid - lo) / step).astype(int)
    return grown[gi[:, 1], gi[:, 0]]
