"""The paper's safety program for one dataset, stated as sparse matrices for Clarabel.

    minimise    ||h||_H^2 + C sum_j w_j xi_j + C_c sum_f xi_f
    subject to  h(p_i) >= r_s                                   barrier points of safe runs
                h(p_k) >= r_b                                   barrier points of semisafe runs
                grad h(p_k) . pdot_k + alpha h(p_k) >= gamma_dyn   on those of semisafe runs
                h(p_j) <= r_f + xi_j,   xi_j >= 0               leading points of failed runs
                h(c_f) <= r_f + xi_f,   xi_f >= 0               the contact of each failed run

``h(p) = sum_i theta_i phi_i(p) + bias`` on lattice centres (:mod:`casl.core.kernel`), ``p`` the
barrier points of the samples (:mod:`casl.learner.rows`). A failure sample the fit puts in
``{h < 0}`` is *blamed*; one it keeps at ``h >= 0`` (paying slack) is *exonerated*: safe runs pass
there, so the failure was not its fault.

Choices the paper leaves open, each a :class:`~casl.learner.config.FitConfig` field:

* **The whole chair** (``barrier``): ``h`` is a function on the floor, read at points on the rim
  of the wheelchair's round footprint rather than at one look-ahead point. A successful run
  vouches for all the floor its footprint covered; a failure blames only its leading rim. With
  one point, ``h`` could not tell a chair heading past an obstacle from one heading into it
  (``docs/worlds.md`` has the measurements).
* **Contacts are unsafe** (``contact_penalty``): the contact of each failed run has its own slack
  at ``contact_penalty x C``, an exact penalty: larger than any multiplier the other rows can
  produce in practice, so ``h(contact) <= r_f`` holds whenever some ``h`` can meet it, and the
  program stays solvable when none can.
* **Resolution where evidence is close** (``fine_width``): a contact the main lattice cannot
  put below zero (a glancing contact centimetres from a successful pass) gets narrow centres
  (``fine_width x sigma``) on a lattice within ``fine_reach`` of their width around it, on top of
  the main lattice, and the program is solved again (:func:`casl.fit`): resolution only where
  opposite evidence is too close for one width, never the whole lattice (narrow centres round
  every contact shrank the learned obstacle, IoU 0.53 -> 0.37 on the paper scenario). Their norm
  is their own RKHS norm (a block-diagonal Gram).
* **The norm is squared** (``theta' K theta``, the RKHS norm of the kernel part). With the plain
  norm the price of blaming one more sample is second order while the saved slack is first order,
  so every sample no safe run vouches for would be blamed. Squared, the trade-off is local.
  ``K`` goes to Clarabel as a sparse quadratic (entries below 1e-5 dropped, a 1e-8 jitter added).
* **Sampling-rate invariance** and **blame toward the end of a failed run**: see
  :mod:`casl.learner.rows`.
* **Unexplored space** (far from all data ``h -> bias``) is a decision: ``optimistic`` fixes
  ``bias = +unexplored_margin``, ``pessimistic`` fixes ``bias = -unexplored_margin`` (only where
  the person has driven is safe), ``fitted`` lets the program choose, as in the paper.
  Pessimistic, the bias alone lets ``h`` fall only over a width: beside a run rewarded highly, it
  stays above the assist's level up to a width beyond where the chair had been, into obstacles
  nobody touched. The option ``frontier`` says "nobody's chair has been here" where it starts: a
  band of floor points ``frontier x sigma`` beyond every point a successful run covered gets
  ``h <= -unexplored_margin + xi``, ``xi >= 0`` at ``C`` each (the chair's default: half a width,
  ``casl.learner.config.DYNAMICS_DEFAULTS``). Two kinds of unexplored floor get no such points:
  slivers between runs that passed on both sides (a closing of the covered floor fills them; they
  became spurious obstacles in the middle of driven floor), and the floor ahead of where a run
  ended (a person stops there because the task is done; the assist must let the chair reach the
  same goal). For the same reason a run that reached the goal vouches, at its last sample, for the
  footprint carried ahead, where the assist reads ``h`` (:func:`casl.learner.rows.goal_ends`).
  ``frontier_width < 1`` puts a narrow centre on every frontier point, so ``h`` can fall from a
  close pass to the frontier within a fraction of a width (``doorway``'s frame lies that close to
  the runs on both sides of the door; its fit asked for them until the door stayed open without,
  and they kept ``casl verify`` from certifying the frame: ``docs/worlds.md``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from casl.core.errors import FitError, InvalidConfig, InvalidDemonstration
from casl.core.kernel import (
    Array,
    lattice_centers,
    occupied_centers,
    rbf_features_sparse,
    rbf_pairs,
    suggest_sigma,
)
from casl.data.demonstrations import Dataset, Label
from casl.learner.config import FitConfig
from casl.learner.rows import (
    Barrier,
    Rows,
    Samples,
    collect,
    contacts,
    goal_ends,
    merge_bounds,
    merge_dynamics,
)

NEGLIGIBLE = 1e-5  # kernel entries below this (beyond ~4.8 sigma) are left out of the program


@dataclass(frozen=True)
class SafetyProgram:
    """One dataset's program in Clarabel's form: minimise ``z' P z / 2 + q' z`` subject to
    ``A z <= b``, with ``z = (theta, [bias], xi, xi_contact)``. Built by :func:`build_program`;
    carries the configuration it was built with and every row's origin."""

    P: sp.csc_matrix  # upper triangle
    q: Array
    A: sp.csc_matrix
    b: Array
    config: FitConfig
    barrier: Barrier
    centers: Array
    widths: Array  # sigma of every centre
    sigma: float  # the main lattice's width
    bias: float | None  # fixed bias, or None when it is a variable (unexplored="fitted")
    lower: Rows
    dynamics_rows: Rows
    failures: Samples
    failure_rows: Rows
    contact_points: Array
    contact_rewards: Array
    frontier_points: Array
    n_samples: int
    build_time: float

    @property
    def n_theta(self) -> int:
        return len(self.centers)

    @property
    def n_xi(self) -> int:
        """Slack variables: one per merged failure row, one per contact, one per frontier point."""
        return len(self.failure_rows) + len(self.contact_points) + len(self.frontier_points)

    @property
    def n_constraints(self) -> int:
        """Rows of ``A`` other than the slacks' own ``xi >= 0``."""
        return self.A.shape[0] - self.n_xi


def choose_sigma(points: Array, cfg: FitConfig) -> float:
    if cfg.sigma is not None:
        return cfg.sigma
    extent = float(np.max(np.ptp(points, axis=0)))
    if not extent > 0:
        raise InvalidDemonstration(
            "all samples lie at one point, so no width can be read from the data; pass sigma explicitly",
            field="states",
        )
    return suggest_sigma(points, fraction=cfg.sigma_fraction)


LATTICE_NODES = 2_000_000  # the bounding box's lattice, before the nodes far from data go


def check_width(points: Array, sigma: float, cfg: FitConfig) -> None:
    """Refuse a width the program cannot hold, before anything is allocated: so narrow that the
    lattice over the runs' bounding box exceeds :data:`LATTICE_NODES` nodes (400 x the default
    ``max_centers``: tens of GiB at ``sigma = 1e-9`` m), or so wide (over 100 x the runs'
    extent) that every kernel value over the data is within 5e-5 of 1: the centres are one
    function, and the program is ill-posed."""
    if not len(points):
        return
    extent = float(np.max(np.ptp(points, axis=0)))
    if points.shape[1] != 2:  # centres in occupied cells only: at most one per point
        if extent > 0 and sigma > 100 * extent:
            raise FitError(
                f"sigma {sigma:.3g} is over 100 x the runs' extent {extent:.3g}: h could not "
                f"vary; give sigma of at most {100 * extent:.3g}",
                status="too_wide",
            )
        return
    if extent > 0 and sigma > 100 * extent:
        raise FitError(
            f"sigma {sigma:.3g} is over 100 x the runs' extent {extent:.3g}: every kernel value "
            "over the data would be within 5e-5 of 1, so h could not vary; give sigma of at most "
            f"{100 * extent:.3g}",
            status="too_wide",
        )
    per_side = np.floor(np.ptp(points, axis=0) / (cfg.center_spacing * sigma))
    nodes = float(np.prod(per_side + 2 * np.floor(cfg.center_margin / cfg.center_spacing) + 1))
    if not nodes <= LATTICE_NODES:
        side = LATTICE_NODES**0.5 - 2 * cfg.center_margin / cfg.center_spacing - 1
        least = _round_up(extent / (cfg.center_spacing * side))
        raise FitError(
            f"sigma {sigma:.3g} is too narrow for runs spanning {extent:.3g}: its lattice of "
            f"centres would have {nodes:.3g} nodes, more than the {LATTICE_NODES:,} a fit can "
            f"hold; give sigma of at least {least:.2g}",
            status="too_large",
        )


def _round_up(value: float) -> float:
    """``value`` rounded up to two significant digits (a bound to quote that still holds)."""
    scale = 10.0 ** (math.floor(math.log10(value)) - 1)
    return math.ceil(value / scale) * scale


def _features(points: Array, centers: Array, widths: Array) -> sp.csr_matrix:
    """``phi_i(p_k)`` without its negligible entries, built sparse."""
    return rbf_features_sparse(points, centers, widths, floor=NEGLIGIBLE)


def _lie_rows(
    points: Array, velocity: Array, centers: Array, widths: Array, alpha: float
) -> sp.csr_matrix:
    """``grad phi_i(p_k) . pdot_k + alpha phi_i(p_k)`` without its negligible entries. The pairs
    come from ``phi >= NEGLIGIBLE / 1e4``: a row entry at least ``NEGLIGIBLE`` with a smaller
    ``phi`` would need ``|pdot| / sigma`` above 1e3 per second."""
    if len(points) == 0:
        return sp.csr_matrix((0, len(centers)))
    k, i, phi = rbf_pairs(points, centers, widths, NEGLIGIBLE * 1e-4)
    along = np.sum(velocity[k] * (centers[i] - points[k]), axis=1)
    value = phi * (along / widths[i] ** 2 + alpha)
    keep = np.abs(value) >= NEGLIGIBLE
    return sp.csr_matrix((value[keep], (k[keep], i[keep])), shape=(len(points), len(centers)))


def _definite_gram(centers: Array, widths: Array) -> sp.csr_matrix:
    """The Gram matrix (:func:`casl.core.kernel.rbf_gram`) without its negligible entries, made safe
    to drop: each row's dropped mass goes onto the diagonal. ``K - D + diag(sum_j |D_ij|)`` is
    ``K`` plus a diagonally dominant matrix, so it stays positive definite however dense the
    lattice (dropping alone broke definiteness below a spacing of about one width), and ``theta'
    K theta`` is changed by at most ``NEGLIGIBLE`` per neighbour; a 1e-8 jitter on top. Built
    sparse from the pairs with ``K_ij >= 1e-13`` (the rest, fewer than 1e-13 each, is below the
    jitter)."""
    k, i, value = rbf_pairs(centers, centers, widths, 1e-13)
    same = widths[k] == widths[i]  # one block per width
    k, i, value = k[same], i[same], value[same]
    small = value < NEGLIGIBLE
    dropped = np.bincount(k[small], weights=value[small], minlength=len(centers))
    kept = sp.csr_matrix(
        (value[~small], (k[~small], i[~small])), shape=(len(centers), len(centers))
    )
    return kept + sp.diags(dropped + 1e-8)


def _centres(points: Array, close: Array, sigma: float, cfg: FitConfig) -> tuple[Array, Array]:
    if points.shape[1] != 2:
        return _centres_nd(points, close, sigma, cfg)
    main = lattice_centers(
        points, sigma, spacing=cfg.center_spacing, margin=cfg.center_margin, reach=cfg.center_reach
    )
    fine_sigma = cfg.fine_width * sigma
    if len(close) == 0 or cfg.fine_width >= 1:
        return main, np.full(len(main), sigma)
    fine = lattice_centers(
        close, fine_sigma, spacing=1.0, margin=cfg.fine_reach, reach=cfg.fine_reach
    )
    centres = np.vstack([main, fine])
    return centres, np.concatenate([np.full(len(main), sigma), np.full(len(fine), fine_sigma)])


def _centres_nd(points: Array, close: Array, sigma: float, cfg: FitConfig) -> tuple[Array, Array]:
    """Beyond the plane: centres in the occupied cells of side ``center_spacing x sigma``
    (:func:`casl.core.kernel.occupied_centers`), and narrow ones in the occupied cells of side
    ``fine_width x sigma`` among the points within ``fine_reach`` narrow widths of a contact
    to refine (the contact's own cell always)."""
    main = occupied_centers(points, sigma, spacing=cfg.center_spacing)
    if len(close) == 0 or cfg.fine_width >= 1:
        return main, np.full(len(main), sigma)
    fine_sigma = cfg.fine_width * sigma
    near = cKDTree(close).query(points, distance_upper_bound=cfg.fine_reach * fine_sigma)[0]
    fine = occupied_centers(np.vstack([close, points[np.isfinite(near)]]), fine_sigma)
    centres = np.vstack([main, fine])
    return centres, np.concatenate([np.full(len(main), sigma), np.full(len(fine), fine_sigma)])


def frontier(successes: Samples, centers: Array, sigma: float, cfg: FitConfig) -> Array:
    """Floor points between ``frontier`` and ``frontier + 1.5 merge`` widths from the nearest
    point a successful run covered, on a grid of ``merge x sigma`` over the centres' extent;
    none ahead of where a run ended (nearest to its last sample): a person stops there because
    the task is done, not because the floor beyond is unsafe, and the assist must let the chair
    reach the same goal."""
    if cfg.unexplored != "pessimistic" or cfg.frontier <= 0 or len(successes) == 0:
        return np.zeros((0, centers.shape[1]))
    if centers.shape[1] != 2:
        raise InvalidConfig(
            f"frontier={cfg.frontier:g} is a band on the floor (2-D); h here is "
            f"{centers.shape[1]}-D: use frontier=0"
        )
    step = max(cfg.merge, 0.25) * sigma
    lo, hi = centers.min(axis=0), centers.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    distance, nearest = cKDTree(successes.points).query(
        grid, distance_upper_bound=(cfg.frontier + 2.0 * max(cfg.merge, 0.25)) * sigma
    )
    inner = cfg.frontier * sigma
    band = (distance >= inner) & (distance < inner + 1.5 * step)
    band &= ~_gaps(distance < inner, gx.shape, cells=2)
    ended = np.zeros(len(grid), dtype=bool)
    ended[band] = successes.time_share[nearest[band]] >= 1.0
    return grid[band & ~ended]


def _gaps(explored: NDArray[np.bool_], shape: tuple[int, ...], cells: int) -> NDArray[np.bool_]:
    """Unexplored grid points in slivers between runs that passed on both sides: holes in the
    covered floor that a closing with a disc of ``cells`` fills and that span at most ``(2
    cells)^2`` points (a hole up to about two widths across). A larger hole is floor nobody
    went on, however thin: a partition wall that runs passed on both sides, or an obstacle."""
    mask = explored.reshape(shape)
    r = np.arange(-cells, cells + 1)
    disc = (r[:, None] ** 2 + r[None, :] ** 2) <= cells**2
    pad = cells + 1
    closed = ndimage.binary_closing(np.pad(mask, pad), structure=disc)[pad:-pad, pad:-pad]
    holes, _ = ndimage.label(~mask)
    size = np.bincount(holes.ravel())
    size[np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))] = 0
    small = (size > 0) & (size <= (2 * cells) ** 2)
    return (closed & ~mask & small[holes]).ravel()


Block = tuple[sp.spmatrix, float, "sp.spmatrix | None", Array]


def stack_blocks(blocks: list[Block], free_bias: bool, n_xi: int) -> tuple[sp.csc_matrix, Array]:
    """``A z <= b`` from blocks of rows ``kernel part + bias_coef * bias + slack part <= rhs``
    (a block without slack gets zeros there; the bias column only when it is a variable)."""
    rows, rhs = [], []
    for kernel, bias_coef, slack, bound in blocks:
        n = kernel.shape[0]
        parts = [kernel]
        if free_bias:
            parts.append(sp.csr_matrix(np.full((n, 1), bias_coef)))
        parts.append(slack if slack is not None else sp.csr_matrix((n, n_xi)))
        rows.append(sp.hstack(parts))
        rhs.append(bound)
    return sp.vstack(rows, format="csc"), np.concatenate(rhs)


def build_program(
    dataset: Dataset,
    config: FitConfig | None = None,
    *,
    refine_at: Array | None = None,
    offset: Callable[[Array], Array] | None = None,
) -> SafetyProgram:
    """Assemble the program of the module docstring as sparse matrices (no loop over samples);
    ``refine_at``: points ``(r, d)`` to put narrow centres around (see :func:`casl.fit`);
    ``offset``: the part of ``h`` already known at points ``(k, d)`` (a margins model's, for its
    positional residual): every bound then bounds what is left, ``h_p(x) >= r - offset(x)`` and
    ``h_p(x) <= r_f - offset(x) + xi``, with the bias fixed at 0 (nothing to add away from the
    runs); it takes no barrier condition and, to be 0 away from the runs, no frontier (use
    ``unexplored="optimistic"``)."""
    cfg = config or FitConfig()
    t0 = time.perf_counter()
    if not dataset.demonstrations:
        raise InvalidDemonstration(
            "the dataset has no demonstrations to learn from", field="demonstrations"
        )
    barrier = Barrier.of(dataset, cfg)
    successes = collect(dataset, barrier, ("safe", "semisafe")).concat(goal_ends(dataset, barrier))
    failures = collect(dataset, barrier, ("failure",), leading_only=True)
    contact_points, contact_rewards = contacts(dataset, barrier)
    everything = np.vstack([successes.points, failures.points, contact_points])
    sigma = choose_sigma(everything, cfg)
    check_width(everything, sigma, cfg)
    dim = everything.shape[1]
    refine = (
        np.zeros((0, dim))
        if refine_at is None
        else np.asarray(refine_at, dtype=float).reshape(-1, dim)
    )
    centers, widths = _centres(everything, refine, sigma, cfg)
    if len(centers) > cfg.max_centers:
        raise FitError(
            f"{len(centers)} RBF centres exceed max_centers={cfg.max_centers}: the runs span "
            f"{np.ptp(everything, axis=0).max():.3g} with sigma {sigma:.3g}; raise sigma or center_spacing",
            status="too_large",
        )
    cell = cfg.merge * sigma
    lower = merge_bounds(successes, cell, upper=False)
    upper = merge_bounds(failures, cell, upper=True, time_weight=cfg.failure_time_weight)
    dyn_labels: dict[str, tuple[Label, ...]] = {
        "semisafe": ("semisafe",),
        "successful": ("safe", "semisafe"),
        "none": (),
    }
    dynamics_rows = merge_dynamics(collect(dataset, barrier, dyn_labels[cfg.dynamics_on]), cell)
    if offset is not None:
        if len(dynamics_rows):
            raise InvalidConfig(
                "a residual (offset) takes no barrier condition: dynamics_on='none'"
            )
        lower = replace(lower, reward=lower.reward - offset(lower.points))
        upper = replace(upper, reward=upper.reward - offset(upper.points))
        if len(contact_points):
            contact_rewards = contact_rewards - offset(contact_points)

    far = frontier(successes, centers, sigma, cfg)
    if len(far) and cfg.frontier_width < 1:
        centers = np.vstack([centers, far])
        widths = np.concatenate([widths, np.full(len(far), cfg.frontier_width * sigma)])
    c, m, f, nf = len(centers), len(upper), len(contact_points), len(far)
    n_xi = m + f + nf
    fixed_bias = None
    if cfg.unexplored != "fitted":
        fixed_bias = cfg.unexplored_margin * (1.0 if cfg.unexplored == "optimistic" else -1.0)
    if offset is not None:  # a residual: nothing is left to add away from the runs
        fixed_bias = 0.0
    b0 = fixed_bias or 0.0
    lie = _lie_rows(dynamics_rows.points, dynamics_rows.velocity, centers, widths, cfg.alpha)
    slack_upper = sp.hstack([-sp.eye(m), sp.csr_matrix((m, f + nf))])
    slack_contact = sp.hstack([sp.csr_matrix((f, m)), -sp.eye(f), sp.csr_matrix((f, nf))])
    slack_frontier = sp.hstack([sp.csr_matrix((nf, m + f)), -sp.eye(nf)])
    # Rows "kernel part + bias_coef * bias + slack part <= rhs", one block per kind of constraint.
    blocks = [
        (-_features(lower.points, centers, widths), -1.0, None, -(lower.reward - b0)),
        (-lie, -cfg.alpha, None, -(cfg.gamma_dyn - cfg.alpha * b0) * np.ones(lie.shape[0])),
        (_features(upper.points, centers, widths), 1.0, slack_upper, upper.reward - b0),
        (
            _features(contact_points, centers, widths),
            1.0,
            slack_contact,
            contact_rewards - b0,
        ),
        (
            _features(far, centers, widths),
            1.0,
            slack_frontier,
            np.full(nf, -cfg.unexplored_margin - b0),
        ),
        (sp.csr_matrix((n_xi, c)), 0.0, -sp.eye(n_xi), np.zeros(n_xi)),
    ]
    A, b = stack_blocks(blocks, fixed_bias is None, n_xi)
    nb = 0 if fixed_bias is not None else 1
    gram = _definite_gram(centers, widths) if cfg.norm == "rkhs" else sp.eye(c)
    P = sp.block_diag([2.0 * gram, sp.csc_matrix((nb + n_xi, nb + n_xi))], format="csc")
    slack_weights = np.concatenate(
        [cfg.C * upper.weight, np.full(f, cfg.C * cfg.contact_penalty), np.full(nf, cfg.C)]
    )
    return SafetyProgram(
        P=sp.triu(P, format="csc"),
        q=np.concatenate([np.zeros(c + nb), slack_weights]),
        A=A,
        b=b,
        config=cfg,
        barrier=barrier,
        centers=centers,
        widths=widths,
        sigma=sigma,
        bias=fixed_bias,
        lower=lower,
        dynamics_rows=dynamics_rows,
        failures=failures,
        failure_rows=upper,
        contact_points=contact_points,
        contact_rewards=contact_rewards,
        frontier_points=far,
        n_samples=sum(len(d) for d in dataset.demonstrations),
        build_time=time.perf_counter() - t0,
    )


__all__ = ["NEGLIGIBLE", "SafetyProgram", "build_program", "choose_sigma", "stack_blocks"]
