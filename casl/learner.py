"""The paper's safety program: fit ``h`` and assign the blame of each failed run to its samples.

    minimise    ||h||_H^2 + C sum_j w_j xi_j
    subject to  h(p_i) >= r_s                                   on samples of safe runs
                h(p_k) >= r_b                                   on samples of semisafe runs
                grad h(p_k) . pdot_k + alpha h(p_k) >= gamma_dyn   on semisafe samples
                h(p_j) <= r_f + xi_j,   xi_j >= 0               on samples of failed runs

``h(p) = sum_i theta_i phi_i(p) + bias`` on lattice centres (:mod:`casl.kernel`), ``p`` the barrier
point of the dynamics. A failure sample the fit puts in ``{h < 0}`` is *blamed*; one it keeps at
``h >= 0`` (paying slack) is *exonerated*: safe runs pass there, so the failure was not its fault.

Choices the paper leaves open, made explicit in :class:`FitConfig`:

* **The norm is squared** (``theta' K theta``, the RKHS norm of the kernel part). With the plain
  norm the price of blaming one more sample is second order while the saved slack is first order,
  so every sample no safe run vouches for would be blamed, and how much is blamed would depend on
  data far away. Squared, the trade-off is local and ``C`` means the same on every dataset.
  ``K`` goes to Clarabel as a sparse quadratic (entries below 1e-5 dropped, a 1e-8 jitter added):
  no eigen-check, no ARPACK. The matrices are handed to Clarabel directly; going through cvxpy
  cost a fifth of the fit time in canonicalisation (``tests/test_learner.py`` checks the two agree).
* **Sampling-rate invariance.** Samples are merged onto cells of side ``merge * sigma``: one row per
  occupied cell and class (the tightest reward in it); a failure cell's slack is weighted by the
  failed runs that crossed it, each counted once. The same runs recorded at 50 Hz or 10 Hz give the
  same program, and its size grows with the area visited, not with the number of samples.
* **Blame moves toward the end of a failed run**: each run's weight in a cell is
  ``(p + 1) (t / T)^p`` (``p = failure_time_weight``, mean 1 over the run), so the samples just
  before the collision carry the evidence and the approach, which may well be safe, is cheap to
  exonerate. ``p = 0`` weighs a failed run uniformly, as the paper's program does.
* **Unexplored space** (far from all data ``h -> bias``) is a decision, not an accident of a free
  bias term: ``optimistic`` fixes ``bias = +unexplored_margin`` (unvisited space counts as just
  safe), ``pessimistic`` fixes ``bias = -unexplored_margin`` (only where the person has driven is
  safe), ``fitted`` lets the program choose, as in the paper.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from casl.demonstrations import Dataset, Label
from casl.errors import FitError, InvalidDemonstration
from casl.kernel import (
    Array,
    lattice_centers,
    rbf_directional,
    rbf_features,
    rbf_gram,
    suggest_sigma,
)
from casl.model import SafetyModel

_NEGLIGIBLE = 1e-5  # kernel entries below this (beyond ~4.8 sigma) are left out of the program
_STATUS = {"Solved": "optimal", "AlmostSolved": "optimal_inaccurate"}
_ACCEPTED = ("optimal", "optimal_inaccurate")


class FitConfig(BaseModel):
    """Options of :func:`fit`, with the paper's defaults (``C = 1``, ``gamma_dyn = 0.1``, ``alpha = 1``).

    Lengths are in units of ``sigma`` so that the same defaults serve the unit-square paper
    scenario and rooms measured in metres.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    C: float = Field(default=1.0, gt=0, description="penalty on the failure slack")
    gamma_dyn: float = Field(default=0.1, ge=0, description="margin of the barrier condition")
    alpha: float = Field(
        default=1.0, gt=0, description="class-K gain of the barrier condition [1/s]"
    )
    sigma: float | None = Field(default=None, gt=0, description="RBF width; None: from the data")
    sigma_fraction: float = Field(
        default=1.0 / 12.0,
        gt=0,
        le=1,
        description="if sigma is None: this x the data's larger extent",
    )
    center_spacing: float = Field(default=1.0, ge=0.25, le=4, description="lattice step / sigma")
    center_margin: float = Field(
        default=2.0, ge=0, le=10, description="lattice beyond the data / sigma"
    )
    center_reach: float = Field(
        default=2.5, gt=0, le=10, description="keep centres this near data / sigma"
    )
    merge: float = Field(
        default=0.25, ge=0, le=2, description="merge cell side / sigma; 0: a row per sample"
    )
    norm: Literal["rkhs", "l2"] = Field(default="rkhs", description="theta' K theta, or |theta|^2")
    dynamics_on: Literal["semisafe", "successful", "none"] = Field(
        default="semisafe", description="which samples get the barrier-condition constraint"
    )
    failure_time_weight: float = Field(
        default=6.0, ge=0, le=20, description="p: slack weight (p + 1) (t / T)^p along a failed run"
    )
    unexplored: Literal["optimistic", "pessimistic", "fitted"] = "optimistic"
    unexplored_margin: float = Field(
        default=0.1, gt=0, description="|h| far from all data, if not fitted"
    )
    max_centers: int = Field(default=5000, ge=1, description="refuse to build a larger program")


@dataclass(frozen=True)
class CreditAssignment:
    """The blame of every failure sample, in the dataset's order of failed runs and samples."""

    demonstration_ids: tuple[str, ...]
    demonstration: NDArray[np.int64]  # index into demonstration_ids, per sample
    sample: NDArray[np.int64]  # sample index within its run
    points: Array  # barrier points (k, 2)
    slack: Array  # xi of the row the sample was merged into
    h: Array  # h at the sample

    @property
    def blamed(self) -> NDArray[np.bool_]:
        """Samples the fit assigns to the unsafe set (``h < 0``)."""
        return self.h < 0

    @property
    def exonerated(self) -> NDArray[np.bool_]:
        return ~self.blamed

    def of(self, demonstration_id: str) -> NDArray[np.bool_]:
        """Mask of one failed run's samples."""
        return self.demonstration == self.demonstration_ids.index(demonstration_id)

    def summary(self) -> dict[str, int]:
        return {"failure_samples": int(self.h.size), "blamed": int(np.sum(self.blamed))}


@dataclass(frozen=True)
class FitResult:
    """A fitted model, how the solve went, and the credit assignment of the failed runs."""

    model: SafetyModel
    status: str
    objective: float
    build_time: float  # [s]
    solve_time: float  # [s]
    n_samples: int
    n_constraints: int
    credit: CreditAssignment
    config: FitConfig

    @property
    def n_centers(self) -> int:
        return int(self.model.centers.shape[0])


@dataclass(frozen=True)
class _Samples:
    """Every sample of some runs, flattened: barrier points, their velocities and bookkeeping."""

    points: Array
    velocity: Array
    reward: Array
    run: NDArray[np.int64]
    time_share: Array  # (i + 1) / n within its run

    def where(self, mask: NDArray[np.bool_]) -> _Samples:
        return _Samples(
            self.points[mask],
            self.velocity[mask],
            self.reward[mask],
            self.run[mask],
            self.time_share[mask],
        )


@dataclass(frozen=True)
class _Rows:
    """Constraint rows after merging, and for each sample the row it went into."""

    points: Array
    reward: Array
    velocity: Array
    weight: Array
    row_of_sample: NDArray[np.int64]


def _collect(dataset: Dataset, labels: tuple[Label, ...]) -> _Samples:
    dyn = dataset.dynamics_model()
    demos = [d for d in dataset.demonstrations if d.label in labels]
    if not demos:
        return _Samples(
            np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0)
        )
    states = np.concatenate([d.states for d in demos])
    controls = np.concatenate([d.controls for d in demos])
    counts = np.array([len(d) for d in demos])
    run = np.repeat(np.arange(len(demos)), counts)
    index = np.arange(len(run)) - np.repeat(np.cumsum(counts) - counts, counts)
    return _Samples(
        points=dyn.barrier_point(states),
        velocity=dyn.barrier_velocity(states, controls),
        reward=np.repeat([d.reward for d in demos], counts),
        run=run,
        time_share=(index + 1) / np.repeat(counts, counts),
    )


def _group(keys: NDArray[np.int64]) -> tuple[NDArray[np.int64], int]:
    _, row = np.unique(keys, axis=0, return_inverse=True)
    row = row.reshape(-1)
    return row, int(row.max()) + 1 if row.size else 0


def _mean_by(row: NDArray[np.int64], m: int, values: Array) -> Array:
    total = np.zeros((m, values.shape[1]))
    np.add.at(total, row, values)
    return total / np.bincount(row, minlength=m)[:, None]


def _merge(s: _Samples, cell: float, *, upper: bool, time_weight: float = 0.0) -> _Rows:
    """Bound rows, one per occupied cell (and reward, for the upper bounds of failures)."""
    factor = (time_weight + 1.0) * s.time_share**time_weight
    if cell <= 0 or len(s.reward) == 0:
        return _Rows(s.points, s.reward, s.velocity, factor, np.arange(len(s.reward)))
    keys = np.floor(s.points / cell).astype(np.int64)
    if upper:
        keys = np.column_stack([keys, np.unique(s.reward, return_inverse=True)[1].reshape(-1)])
    row, m = _group(keys)
    reward = np.full(m, np.inf if upper else -np.inf)
    (np.minimum if upper else np.maximum).at(reward, row, s.reward)
    # Each run crossing a cell counts once there, with its largest time-to-end factor.
    run_cell, inverse = np.unique(np.column_stack([row, s.run]), axis=0, return_inverse=True)
    per_run = np.zeros(len(run_cell))
    np.maximum.at(per_run, inverse.reshape(-1), factor)
    weight = np.bincount(run_cell[:, 0], weights=per_run, minlength=m).astype(float)
    return _Rows(_mean_by(row, m, s.points), reward, _mean_by(row, m, s.velocity), weight, row)


def _merge_dynamics(s: _Samples, cell: float) -> _Rows:
    """Barrier-condition rows, one per cell and heading octant, so that crossing runs keep theirs."""
    s = s.where(np.linalg.norm(s.velocity, axis=1) > 1e-12)
    if cell <= 0 or len(s.reward) == 0:
        return _Rows(
            s.points, s.reward, s.velocity, np.ones(len(s.reward)), np.arange(len(s.reward))
        )
    heading = np.arctan2(s.velocity[:, 1], s.velocity[:, 0])
    octant = np.floor((heading + np.pi) / (np.pi / 4)).astype(np.int64) % 8
    row, m = _group(np.column_stack([np.floor(s.points / cell).astype(np.int64), octant]))
    return _Rows(
        _mean_by(row, m, s.points), np.zeros(m), _mean_by(row, m, s.velocity), np.ones(m), row
    )


def _sparse(a: Array) -> sp.csr_matrix:
    a[np.abs(a) < _NEGLIGIBLE] = 0.0
    return sp.csr_matrix(a)


@dataclass(frozen=True)
class SafetyProgram:
    """The program of one dataset in Clarabel's form: minimise ``z' P z / 2 + q' z`` subject to
    ``A z <= b``, with ``z = (theta, [bias], xi)``. Built by :func:`build_program`."""

    P: sp.csc_matrix  # upper triangle
    q: Array
    A: sp.csc_matrix
    b: Array
    n_theta: int
    bias: float | None  # fixed bias, or None when it is a variable (unexplored="fitted")
    centers: Array
    sigma: float
    failures: _Samples
    failure_rows: _Rows
    n_samples: int
    build_time: float

    @property
    def n_xi(self) -> int:
        return len(self.failure_rows.reward)

    @property
    def n_constraints(self) -> int:
        """Rows of ``A`` other than the slacks' own ``xi >= 0``."""
        return self.A.shape[0] - self.n_xi


def _choose_sigma(points: Array, cfg: FitConfig) -> float:
    if cfg.sigma is not None:
        return cfg.sigma
    extent = float(np.max(np.ptp(points, axis=0)))
    if not extent > 0:
        raise InvalidDemonstration(
            "all samples lie at one point, so no width can be read from the data; pass sigma explicitly",
            field="states",
        )
    return suggest_sigma(points, fraction=cfg.sigma_fraction)


def build_program(dataset: Dataset, config: FitConfig | None = None) -> SafetyProgram:
    """Assemble the program of the module docstring as sparse matrices (no loop over samples)."""
    cfg = config or FitConfig()
    t0 = time.perf_counter()
    if not dataset.demonstrations:
        raise InvalidDemonstration(
            "the dataset has no demonstrations to learn from", field="demonstrations"
        )
    everything = _collect(dataset, ("safe", "semisafe", "failure"))
    sigma = _choose_sigma(everything.points, cfg)
    cell = cfg.merge * sigma
    centers = lattice_centers(
        everything.points,
        sigma,
        spacing=cfg.center_spacing,
        margin=cfg.center_margin,
        reach=cfg.center_reach,
    )
    if len(centers) > cfg.max_centers:
        raise FitError(
            f"{len(centers)} RBF centres exceed max_centers={cfg.max_centers}: the runs span "
            f"{np.ptp(everything.points, axis=0).max():.3g} with sigma {sigma:.3g}; raise sigma or center_spacing",
            status="too_large",
        )
    lower = _merge(_collect(dataset, ("safe", "semisafe")), cell, upper=False)
    failures = _collect(dataset, ("failure",))
    upper = _merge(failures, cell, upper=True, time_weight=cfg.failure_time_weight)
    dyn_labels: tuple[Label, ...] = {  # type: ignore[assignment]  # literal tuples
        "semisafe": ("semisafe",),
        "successful": ("safe", "semisafe"),
        "none": (),
    }[cfg.dynamics_on]
    barrier = _merge_dynamics(_collect(dataset, dyn_labels), cell)

    c, m = len(centers), len(upper.reward)
    fixed_bias = None
    if cfg.unexplored != "fitted":
        fixed_bias = cfg.unexplored_margin * (1.0 if cfg.unexplored == "optimistic" else -1.0)
    b0 = fixed_bias or 0.0
    lie = rbf_directional(barrier.points, barrier.velocity, centers, sigma)
    lie += cfg.alpha * rbf_features(barrier.points, centers, sigma)
    # Rows "kernel part + bias_coef * bias - xi <= rhs", one block per kind of constraint.
    blocks = [
        (-_sparse(rbf_features(lower.points, centers, sigma)), -1.0, None, -(lower.reward - b0)),
        (-_sparse(lie), -cfg.alpha, None, -(cfg.gamma_dyn - cfg.alpha * b0) * np.ones(len(lie))),
        (_sparse(rbf_features(upper.points, centers, sigma)), 1.0, -sp.eye(m), upper.reward - b0),
        (sp.csr_matrix((m, c)), 0.0, -sp.eye(m), np.zeros(m)),
    ]
    rows, rhs = [], []
    for kernel, bias_coef, slack, bound in blocks:
        n = kernel.shape[0]
        parts = [kernel]
        if fixed_bias is None:
            parts.append(sp.csr_matrix(np.full((n, 1), bias_coef)))
        parts.append(slack if slack is not None else sp.csr_matrix((n, m)))
        rows.append(sp.hstack(parts))
        rhs.append(bound)
    nb = 0 if fixed_bias is not None else 1
    if cfg.norm == "rkhs":
        gram = _sparse(rbf_gram(centers, sigma)) + 1e-8 * sp.eye(c)
    else:
        gram = sp.eye(c)
    P = sp.block_diag([2.0 * gram, sp.csc_matrix((nb + m, nb + m))], format="csc")
    return SafetyProgram(
        P=sp.triu(P, format="csc"),
        q=np.concatenate([np.zeros(c + nb), cfg.C * upper.weight]),
        A=sp.vstack(rows, format="csc"),
        b=np.concatenate(rhs),
        n_theta=c,
        bias=fixed_bias,
        centers=centers,
        sigma=sigma,
        failures=failures,
        failure_rows=upper,
        n_samples=len(everything.reward),
        build_time=time.perf_counter() - t0,
    )


def _clarabel_settings() -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # QDLDL beats the multithreaded default on these small, fairly dense KKT systems.
    settings.direct_solve_method = "qdldl"
    return settings


def solve_program(program: SafetyProgram, dataset: Dataset, config: FitConfig) -> FitResult:
    """Solve with Clarabel; raises :class:`FitError` unless it reports an (almost) solved problem."""
    t0 = time.perf_counter()
    cones = [clarabel.NonnegativeConeT(program.A.shape[0])]
    solver = clarabel.DefaultSolver(
        program.P, program.q, program.A, program.b, cones, _clarabel_settings()
    )
    solution = solver.solve()
    solve_time = time.perf_counter() - t0
    status = _STATUS.get(str(solution.status), str(solution.status))
    if status not in _ACCEPTED:
        raise FitError(
            f"Clarabel reports the safety program {status}; check that the rewards are consistent "
            "(r_f < 0 <= r_b < r_s), or lower gamma_dyn",
            status=status,
        )
    z = np.asarray(solution.x)
    c = program.n_theta
    bias = program.bias if program.bias is not None else float(z[c])
    objective = float(solution.obj_val)
    model = SafetyModel(
        sigma=program.sigma,
        centers=program.centers,
        theta=z[:c],
        bias=bias,
        dynamics=dataset.dynamics,
        dynamics_params=dataset.dynamics_params,
        info={
            "fit": {
                "config": config.model_dump(mode="json"),
                "solver": "clarabel",
                "status": status,
                "objective": objective,
                "timings": {"build_s": program.build_time, "solve_s": solve_time},
                "samples": program.n_samples,
                "centers": c,
                "constraints": program.n_constraints,
            }
        },
    )
    return FitResult(
        model=model,
        status=status,
        objective=objective,
        build_time=program.build_time,
        solve_time=solve_time,
        n_samples=program.n_samples,
        n_constraints=program.n_constraints,
        credit=_credit(program, dataset, model, z[len(z) - program.n_xi :]),
        config=config,
    )


def _credit(
    program: SafetyProgram, dataset: Dataset, model: SafetyModel, slack_rows: Array
) -> CreditAssignment:
    failed = dataset.failures
    f = program.failures
    return CreditAssignment(
        demonstration_ids=tuple(d.id for d in failed),
        demonstration=f.run,
        sample=np.concatenate([np.arange(len(d)) for d in failed])
        if failed
        else np.zeros(0, np.int64),
        points=f.points,
        slack=slack_rows[program.failure_rows.row_of_sample] if len(f.reward) else np.zeros(0),
        h=model.h(f.points) if len(f.reward) else np.zeros(0),
    )


def fit(dataset: Dataset, config: FitConfig | None = None) -> FitResult:
    """Fit ``h`` to ``dataset`` and assign the blame of its failures (see the module docstring)."""
    cfg = config or FitConfig()
    return solve_program(build_program(dataset, cfg), dataset, cfg)
