"""The filter's rows exactly, at given states (:func:`_rows`: what the tests hold the cells'
bounds to), and an exact test whether some input of the box meets a set of rows
(:func:`feasible_rows`: what a violation is proved with)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from casl.assessment.verification.assist import _Assist
from casl.core.kernel import Array, rbf_features
from casl.core.model import SafetyModel


def _rows(
    model: SafetyModel, a: _Assist, states: Array
) -> tuple[Array, Array, NDArray[np.bool_], Array]:
    """The filter's rows at states ``(N, 3)``: ``C (N, K, 2)``, ``d (N, K)``, ``used (N, K)`` and
    ``h (N, K)``, as :meth:`casl.SafetyFilter._constraints` builds them."""
    p = a.pts
    cos, sin = np.cos(states[:, 2]), np.sin(states[:, 2])
    heading = np.stack([cos, sin], axis=-1)  # (N, 2)
    left = np.stack([-sin, cos], axis=-1)
    pts = states[:, None, :2] + p.ahead[None, :, None] * heading[:, None, :] + p.rims[None]
    flat = pts.reshape(-1, 2)
    w = rbf_features(flat, model.centers, model.kernel_widths)  # one kernel matrix for h, grad
    h = (w @ model.theta + model.bias).reshape(pts.shape[:2])
    w *= model.theta / model.kernel_widths**2
    g = (w @ model.centers - w.sum(axis=1, keepdims=True) * flat).reshape(pts.shape)
    c = np.stack(
        [np.einsum("nkp,np->nk", g, heading), p.ahead * np.einsum("nkp,np->nk", g, left)], axis=-1
    )
    behind = p.rims @ heading.T < 0.0  # (K, N)
    used: NDArray[np.bool_] = np.asarray(~p.rear[None, :] | (behind.T & (c[..., 0] > 0.0)))
    return c, -a.phi(h - a.level), used, h


def feasible_rows(
    c: Array, d: Array, used: NDArray[np.bool_], u_min: Array, u_max: Array
) -> NDArray[np.bool_]:
    """Whether some ``u`` of the box meets ``c_k . u >= d_k`` for every used row, per state:
    ``c (N, K, 2)``, ``d``, ``used (N, K)``. Exact: a non-empty polygon has a vertex where two
    lines (box edges or rows) cross, so some such crossing meets every row."""
    n, k = d.shape
    tol = 1e-9 * (1.0 + np.abs(d))
    dd = np.where(used, d, -np.inf)
    cc = np.where(used[..., None], c, 0.0)
    corners = np.array(
        [[u_min[0], u_min[1]], [u_min[0], u_max[1]], [u_max[0], u_min[1]], [u_max[0], u_max[1]]]
    )
    cand = [np.broadcast_to(corners, (n, 4, 2))]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in (0, 1):  # a row's line on a box edge u[axis] = bound
            for bound in (u_min[axis], u_max[axis]):
                other = (dd - cc[..., axis] * bound) / cc[..., 1 - axis]
                pt = np.empty((n, k, 2))
                pt[..., axis] = bound
                pt[..., 1 - axis] = other
                cand.append(pt)
        i, j = np.triu_indices(k, 1)
        a0, a1, b0, b1 = cc[:, i, 0], cc[:, i, 1], cc[:, j, 0], cc[:, j, 1]
        det = a0 * b1 - a1 * b0
        di, dj = dd[:, i], dd[:, j]
        cand.append(np.stack([(di * b1 - dj * a1) / det, (a0 * dj - b0 * di) / det], axis=-1))
    pts = np.concatenate(cand, axis=1)  # (N, P, 2)
    span = np.abs(u_max - u_min) * 1e-9 + 1e-12
    inside = np.all(np.isfinite(pts), axis=-1) & np.all(
        (pts >= u_min - span) & (pts <= u_max + span), axis=-1
    )
    pts = np.minimum(np.maximum(np.nan_to_num(pts), u_min), u_max)
    slack = np.matmul(pts, cc.transpose(0, 2, 1)) - dd[:, None, :]  # (N, P, K)
    ok = np.all(slack >= -tol[:, None, :], axis=-1) & inside
    return ok.any(axis=1)
