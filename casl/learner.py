"""The paper's safety program: fit ``h`` and assign the blame of each failed run to its samples.

    minimise    ||h|| + C sum_j w_j xi_j
    subject to  h(p_i) >= r_s                          on samples of safe runs
                h(p_k) >= r_b                          on samples of semisafe runs
                grad h(p_k) . pdot_k + alpha h(p_k) >= gamma_dyn   on semisafe samples (option)
                h(p_j) <= r_f + xi_j,  xi_j >= 0       on samples of failed runs

``h`` is an RBF expansion on lattice centres (:mod:`casl.kernel`). A failure sample whose slack is
zero is *blamed* (the fit puts it in ``{h < 0}``); one whose slack is large is *exonerated*: safe
runs pass there, so the failure cannot be its fault.

Choices the paper leaves open, made explicit in :class:`FitConfig`:

* **Sampling-rate invariance.** Samples are merged onto cells of side ``merge * sigma``: one
  constraint per occupied cell and class (the tightest reward in it), and one slack per failure cell
  weighted by the number of failed runs that crossed it. A run recorded at 50 Hz and the same run
  at 10 Hz give the same program, and its size grows with the area visited, not the sample count.
* **The norm** is the RKHS norm ``sqrt(theta' K theta)`` through a Cholesky factor of the centres'
  Gram matrix (plus a small jitter), so Clarabel gets a second-order cone, not a quad form that
  needs an eigen-check; ``l2`` (``||theta||``) is the alternative.
* **Unexplored space** (far from all data ``h -> bias``) is a decision, not an accident of a free
  bias term: ``optimistic`` fixes ``bias = +unexplored_margin`` (unvisited space counts as safe,
  just), ``pessimistic`` fixes ``bias = -unexplored_margin`` (only where the user has driven is
  safe), ``fitted`` lets the program choose (the paper's form).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from casl.demonstrations import Dataset
from casl.errors import FitError, InvalidDemonstration
from casl.kernel import Array, lattice_centers, rbf_directional, rbf_features, rbf_gram, suggest_sigma
from casl.model import SafetyModel

_NEGLIGIBLE = 1e-9  # kernel entries below this are dropped from the sparse constraint matrices


class FitConfig(BaseModel):
    """Options of :func:`fit`, with the paper's defaults (``C = 1``, ``gamma_dyn = 0.1``, ``alpha = 1``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    C: float = Field(default=1.0, gt=0, description="penalty on the failure slack")
    gamma_dyn: float = Field(default=0.1, ge=0, description="margin of the barrier condition")
    alpha: float = Field(default=1.0, gt=0, description="class-K gain of the barrier condition")
    sigma: float | None = Field(default=None, gt=0, description="RBF width; None: from the data")
    sigma_fraction: float = Field(
        default=1.0 / 16.0, gt=0, le=1, description="sigma = this x the data's larger extent, if None"
    )
    center_spacing: float = Field(default=1.0, gt=0.2, le=4, description="lattice step / sigma")
    center_margin: float = Field(default=2.0, ge=0, le=10, description="lattice beyond data / sigma")
    center_reach: float = Field(default=2.5, gt=0, le=10, description="keep centres this near data / sigma")
    merge: float = Field(default=0.25, ge=0, le=2, description="merge cell side / sigma; 0: no merge")
    norm: Literal["rkhs", "l2"] = "rkhs"
    dynamics_on: Literal["semisafe", "successful", "none"] = Field(
        default="semisafe", description="samples that get the barrier-condition constraint"
    )
    failure_time_weight: float = Field(
        default=0.0, ge=0, le=10,
        description="exponent p: a failure sample's slack weight grows as (t / T)^p toward the end",
    )
    unexplored: Literal["optimistic", "pessimistic", "fitted"] = "optimistic"
    unexplored_margin: float = Field(default=0.1, gt=0, description="|bias| when not fitted")
    max_centers: int = Field(default=4000, ge=1, description="refuse to build a larger program")


@dataclass(frozen=True)
class CreditAssignment:
    """Blame of every failure sample: slack ``xi``, ``h`` and whether the fit blamed it (``h < 0``)."""

    demonstration_ids: tuple[str, ...]
    demonstration: NDArray[np.int64]
    sample: NDArray[np.int64]
    points: Array
    slack: Array
    h: Array

    @property
    def blamed(self) -> NDArray[np.bool_]:
        return self.h < 0

    @property
    def exonerated(self) -> NDArray[np.bool_]:
        return ~self.blamed

    def of(self, demonstration_id: str) -> NDArray[np.bool_]:
        """Mask of the samples of one failed run (in sample order)."""
        index = self.demonstration_ids.index(demonstration_id)
        return self.demonstration == index

    def summary(self) -> dict[str, int]:
        return {"failure_samples": int(self.h.size), "blamed": int(np.sum(self.blamed))}


@dataclass(frozen=True)
class FitResult:
    """A fitted model, how the solve went, and the credit assignment of the failed runs."""

    model: SafetyModel
    status: str
    objective: float
    build_time: float
    solve_time: float
    n_samples: int
    n_constraints: int
    credit: CreditAssignment
    config: FitConfig

    @property
    def n_centers(self) -> int:
        return int(self.model.centers.shape[0])


@dataclass(frozen=True)
class _Rows:
    """Merged constraint rows of one class: points, rewards, velocities, slack weights, and for each
    original sample the row it was merged into."""

    points: Array
    reward: Array
    velocity: Array
    weight: Array
    row_of_sample: NDArray[np.int64]


@dataclass(frozen=True)
class _Samples:
    points: Array
    velocity: Array
    reward: Array
    run: NDArray[np.int64]
    time_share: Array  # t / T within the run, in (0, 1]


def _collect(dataset: Dataset, labels: tuple[str, ...]) -> _Samples:
    dyn = dataset.dynamics_model()
    demos = [d for d in dataset.demonstrations if d.label in labels]
    if not demos:
        empty = np.zeros((0, 2))
        return _Samples(empty, empty, np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0))
    states = np.concatenate([d.states for d in demos])
    controls = np.concatenate([d.controls for d in demos])
    lengths = np.array([len(d) for d in demos])
    share = np.concatenate([np.arange(1, n + 1) / n for n in lengths])
    return _Samples(
        points=dyn.barrier_point(states),
        velocity=dyn.barrier_velocity(states, controls),
        reward=np.repeat([d.reward for d in demos], lengths),
        run=np.repeat(np.arange(len(demos)), lengths),
        time_share=share,
    )


def _merge(s: _Samples, cell: float, *, lower_bound: bool, time_weight: float) -> _Rows:
    """One row per occupied cell (and reward, for failures); see the module docstring."""
    n = len(s.reward)
    if n == 0 or cell <= 0:
        w = s.time_share**time_weight * (time_weight + 1) if n else np.zeros(0)
        return _Rows(s.points, s.reward, s.velocity, w, np.arange(n))
    key_cells = np.floor(s.points / cell).astype(np.int64)
    if lower_bound:
        keys = key_cells
    else:  # failures with different rewards keep different rows
        keys = np.column_stack([key_cells, np.unique(s.reward, return_inverse=True)[1]])
    _, row, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    row = row.reshape(-1)
    m = counts.size
    points = np.zeros((m, 2))
    np.add.at(points, row, s.points)
    points /= counts[:, None]
    velocity = np.zeros((m, 2))
    np.add.at(velocity, row, s.velocity)
    velocity /= counts[:, None]
    reward = np.full(m, -np.inf if lower_bound else np.inf)
    (np.maximum if lower_bound else np.minimum).at(reward, row, s.reward)
    # Slack weight: each failed run crossing the cell counts once (times its time-to-end factor).
    factor = s.time_share**time_weight * (time_weight + 1)
    run_row, inverse = np.unique(np.column_stack([row, s.run]), axis=0, return_inverse=True)
    per_run = np.zeros(len(run_row))
    np.maximum.at(per_run, inverse.reshape(-1), factor)
    weight = np.bincount(run_row[:, 0], weights=per_run, minlength=m)
    return _Rows(points, reward, velocity, weight, row)


def _dynamics_rows(dataset: Dataset, cfg: FitConfig, cell: float) -> _Rows:
    """Rows of the barrier condition: merged per cell and heading octant, so crossing runs keep theirs."""
    labels = {"semisafe": ("semisafe",), "successful": ("safe", "semisafe"), "none": ()}[cfg.dynamics_on]
    s = _collect(dataset, labels)
    moving = np.linalg.norm(s.velocity, axis=1) > 1e-9
    s = _Samples(s.points[moving], s.velocity[moving], s.reward[moving], s.run[moving], s.time_share[moving])
    if len(s.reward) == 0 or cell <= 0:
        return _merge(s, 0.0, lower_bound=True, time_weight=0.0)
    octant = np.floor((np.arctan2(s.velocity[:, 1], s.velocity[:, 0]) + np.pi) / (np.pi / 4)).astype(np.int64) % 8
    keys = np.column_stack([np.floor(s.points / cell).astype(np.int64), octant])
    _, row, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    row = row.reshape(-1)
    m = counts.size
    points = np.zeros((m, 2))
    velocity = np.zeros((m, 2))
    np.add.at(points, row, s.points)
    np.add.at(velocity, row, s.velocity)
    return _Rows(points / counts[:, None], np.zeros(m), velocity / counts[:, None], np.ones(m), row)


def _sparse(a: Array) -> sp.csr_matrix:
    a = a.copy()
    a[np.abs(a) < _NEGLIGIBLE] = 0.0
    return sp.csr_matrix(a)


def _norm_factor(centers: Array, sigma: float, norm: str) -> Array | None:
    """Upper-triangular ``R`` with ``R' R = K + jitter I``, or None for the plain ``l2`` norm."""
    if norm == "l2":
        return None
    gram = rbf_gram(centers, sigma)
    jitter = 1e-8 * len(centers)
    return np.linalg.cholesky(gram + jitter * np.eye(len(centers))).T


def _check_fittable(dataset: Dataset) -> None:
    if not dataset.demonstrations:
        raise InvalidDemonstration("the dataset has no demonstrations to learn from", field="demonstrations")


def fit(dataset: Dataset, config: FitConfig | None = None) -> FitResult:
    """Fit ``h`` to ``dataset`` (see the module docstring); raises :class:`FitError` if Clarabel fails."""
    cfg = config or FitConfig()
    _check_fittable(dataset)
    t0 = time.perf_counter()
    dyn = dataset.dynamics_model()
    everything = _collect(dataset, ("safe", "semisafe", "failure"))
    sigma = cfg.sigma if cfg.sigma is not None else suggest_sigma(everything.points, fraction=cfg.sigma_fraction)
    cell = cfg.merge * sigma
    centers = lattice_centers(
        everything.points, sigma, spacing=cfg.center_spacing, margin=cfg.center_margin, reach=cfg.center_reach
    )
    if len(centers) > cfg.max_centers:
        raise FitError(
            f"{len(centers)} RBF centres exceed max_centers={cfg.max_centers}; raise sigma "
            f"(now {sigma:.3g}) or center_spacing",
            status="too_large",
        )
    safe = _merge(_collect(dataset, ("safe",)), cell, lower_bound=True, time_weight=0.0)
    semisafe = _merge(_collect(dataset, ("semisafe",)), cell, lower_bound=True, time_weight=0.0)
    failure_samples = _collect(dataset, ("failure",))
    failure = _merge(failure_samples, cell, lower_bound=False, time_weight=cfg.failure_time_weight)
    dyn_rows = _dynamics_rows(dataset, cfg, cell)

    theta = cp.Variable(len(centers), name="theta")
    bias: cp.Variable | float
    if cfg.unexplored == "fitted":
        bias = cp.Variable(name="bias")
    else:
        bias = cfg.unexplored_margin * (1.0 if cfg.unexplored == "optimistic" else -1.0)
    factor = _norm_factor(centers, sigma, cfg.norm)
    objective = cp.sum_squares(factor @ theta if factor is not None else theta)
    constraints = []
    lower = [rows for rows in (safe, semisafe) if len(rows.reward)]
    if lower:
        points = np.concatenate([r.points for r in lower])
        reward = np.concatenate([r.reward for r in lower])
        constraints.append(_sparse(rbf_features(points, centers, sigma)) @ theta + bias >= reward)
    if len(dyn_rows.reward):
        lie = rbf_directional(dyn_rows.points, dyn_rows.velocity, centers, sigma)
        lie += cfg.alpha * rbf_features(dyn_rows.points, centers, sigma)
        constraints.append(_sparse(lie) @ theta + cfg.alpha * bias >= cfg.gamma_dyn)
    xi = None
    if len(failure.reward):
        xi = cp.Variable(len(failure.reward), nonneg=True, name="xi")
        constraints.append(_sparse(rbf_features(failure.points, centers, sigma)) @ theta + bias <= failure.reward + xi)
        objective = objective + cfg.C * (failure.weight @ xi)
    problem = cp.Problem(cp.Minimize(objective), constraints)
    t1 = time.perf_counter()
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise FitError(f"Clarabel failed: {exc}", status="solver_error") from exc
    t2 = time.perf_counter()
    status = str(problem.status)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or theta.value is None:
        raise FitError(
            f"the safety program is {status}; check that failure and success rewards are "
            "consistent, or relax gamma_dyn",
            status=status,
        )
    bias_value = float(bias.value) if isinstance(bias, cp.Variable) else float(bias)
    timings = {"build_s": t1 - t0, "solve_s": t2 - t1}
    model = SafetyModel(
        sigma=sigma,
        centers=centers,
        theta=np.asarray(theta.value),
        bias=bias_value,
        dynamics=dyn.name,
        dynamics_params=dataset.dynamics_params,
        info={
            "fit": {
                "config": cfg.model_dump(mode="json"),
                "status": status,
                "objective": float(problem.value),
                "timings": timings,
                "samples": len(everything.reward),
                "constraints": int(sum(c.size for c in constraints)),
            }
        },
    )
    slack_rows = np.asarray(xi.value) if xi is not None else np.zeros(0)
    failed_ids = tuple(d.id for d in dataset.failures)
    credit = CreditAssignment(
        demonstration_ids=failed_ids,
        demonstration=failure_samples.run,
        sample=np.concatenate([np.arange(len(d)) for d in dataset.failures]) if failed_ids else np.zeros(0, dtype=np.int64),
        points=failure_samples.points,
        slack=slack_rows[failure.row_of_sample] if len(slack_rows) else np.zeros(0),
        h=model.h(failure_samples.points) if len(failure_samples.reward) else np.zeros(0),
    )
    return FitResult(
        model=model,
        status=status,
        objective=float(problem.value),
        build_time=t1 - t0,
        solve_time=t2 - t1,
        n_samples=len(everything.reward),
        n_constraints=int(sum(c.size for c in constraints)),
        credit=credit,
        config=cfg,
    )
