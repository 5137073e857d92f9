"""How uncertain the learned ``h`` is, on floor points or on states: :func:`uncertainty`.

Four measures (``measure=``), all from one fit; ``docs/suggest.md`` has the maths and the
measurement of which predicts where the next run changes ``h`` (``bench/uncertainty_measures.py``):

* ``laplace``: a Laplace approximation of the fit's own program. Its objective is
  ``theta' K theta`` plus linear slack costs, so, read as a log-density, the prior of the kernel
  weights is ``N(0, (2K)^-1)``. At the optimum every *binding* bound row (``h(p_j) = r_j`` within
  ``tol``: the rows that carry the dual) pins ``h`` there; replaced by a Gaussian observation of
  variance ``s^2`` it gives the posterior precision ``Lambda = 2K + Phi_A' Phi_A / s^2``. Rows that
  do not bind (``h`` well above a safe bound, a failure row paying slack) say nothing about
  ``h``'s curvature and add nothing. ``var h(p) = phi(p)' Lambda^-1 phi(p)``; where the lattice does
  not reach, the part of the prior variance it cannot represent, ``1/2 - phi' (2K)^-1 phi``, is
  added (nobody knows ``h`` there: it is the fit's decision about unexplored floor). Reported as
  ``u = sqrt(var / (1/2))`` in ``[0, 1]``: 1 is as uncertain as before any data.
* ``posterior``: the same with every bound row as an observation (binding or not): a smooth
  data density in the kernel's own metric.
* ``density``: ``1 - exp(-d^2 / (2 sigma^2))``, ``d`` the distance to the nearest barrier point any
  run covered (the hybrid-CBF works' neighbour count, smoothed).
* ``coverage`` (default, the measured choice): the bootstrap's spread in closed form, with no refit.
A resample leaves out each
  run with probability ``(1 - 1/n)^n ~ e^-1``, so all ``k(p)`` runs that covered ``p`` (came within
  ``sigma``) with probability ``q = e^-k``; then ``h(p)`` falls back to the bias ``b``. The spread of
  that two-valued ``h`` is ``u = |h(p) - b| sqrt(q (1 - q))`` (units of ``h``): large where ``h``
  rests on one or two runs, zero where many agree and where no run went (``h`` is the bias there
  whatever the resample).
* ``bootstrap``: the spread (standard deviation, in units of ``h``) of ``h`` over ``samples``
  refits to runs resampled with replacement. Each refit is a full fit (0.3-1.8 s for 20 runs):
  expensive, so never the default.

The uncertainty of a state is the largest over its learned barrier points (the chair's rim).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike
from scipy import ndimage
from scipy.spatial import cKDTree

from casl.core.errors import InvalidConfig
from casl.core.kernel import Array, rbf_features, rbf_gram
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.learner import FitConfig, FitResult, fit
from casl.learner.program import SafetyProgram, build_program
from casl.learner.rows import collect

Measure = Literal["laplace", "posterior", "density", "coverage", "bootstrap"]
MEASURES: tuple[Measure, ...] = ("laplace", "posterior", "density", "coverage", "bootstrap")
DEFAULT_MEASURE: Measure = "coverage"
NOISE = 0.1  # s: std of a binding row read as an observation of h (units of h)
BINDING = 0.05  # tol: a bound row binds when |h(p) - r| is below this
PRIOR_VAR = 0.5  # phi' (2K)^-1 phi inside a lattice of spacing sigma: the prior variance of h
_CHUNK = 2048  # query points per block (a block's features are chunk x centres floats)


@dataclass(frozen=True, eq=False)
class Uncertainty:
    """An uncertainty measure of one fit, ready to evaluate many times (:func:`uncertainty_of`)."""

    measure: Measure
    model: SafetyModel
    _chol: Array | None = None  # Cholesky factor of Lambda (laplace, posterior)
    _prior_chol: Array | None = None  # of 2K
    _tree: cKDTree | None = None  # covered barrier points (density)
    _models: tuple[SafetyModel, ...] = field(default_factory=tuple)  # refits (bootstrap)
    _runs: Array | None = None  # runs covering each cell (coverage)
    _origin: Array | None = None  # lower-left corner of that grid
    _cell: float = 0.0

    def points(self, points: ArrayLike, *, h: Array | None = None) -> Array:
        """Uncertainty at floor points ``(k, 2)``: ``(k,)`` (``[0, 1]``, or ``h`` units for
        ``bootstrap``); ``h``: the model's ``h`` there, if already known (``coverage`` needs it)."""
        p = np.atleast_2d(np.asarray(points, dtype=float)).reshape(-1, 2)
        if self.measure == "density":
            assert self._tree is not None
            d, _ = self._tree.query(p)
            return np.asarray(1.0 - np.exp(-(d**2) / (2.0 * self.model.sigma**2)), dtype=float)
        if self.measure == "bootstrap":
            return np.std(np.stack([m.h(p) for m in self._models]), axis=0)
        if self.measure == "coverage":
            q = np.exp(-self.covering(p))
            hp = self.model.h(p) if h is None else np.asarray(h, dtype=float)
            return np.abs(hp - self.model.bias) * np.sqrt(q * (1.0 - q))
        out = np.empty(len(p))
        for start in range(0, len(p), _CHUNK):
            block = p[start : start + _CHUNK]
            phi = rbf_features(block, self.model.centers, self.model.kernel_widths).T  # (c, k)
            post = _quad(self._chol, phi)
            prior = _quad(self._prior_chol, phi)
            var = post + np.maximum(PRIOR_VAR - prior, 0.0)
            out[start : start + len(block)] = np.sqrt(np.clip(var / PRIOR_VAR, 0.0, 1.0))
        return out

    def covering(self, points: ArrayLike) -> Array:
        """How many runs came within ``sigma`` of each floor point ``(k, 2)``: ``(k,)`` (the
        ``coverage`` measure's ``k(p)``; ``e^-k`` is the share of bootstrap resamples in which
        no run went there)."""
        if self._runs is None or self._origin is None:
            raise InvalidConfig(f"the {self.measure} measure does not count runs; use coverage")
        p = np.atleast_2d(np.asarray(points, dtype=float)).reshape(-1, 2)
        ij = np.floor((p - self._origin) / self._cell).astype(np.int64)
        ny, nx = self._runs.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        k = np.zeros(len(p))
        k[inside] = self._runs[ij[inside, 1], ij[inside, 0]]
        return k

    def states(self, states: ArrayLike) -> Array:
        """Uncertainty of states ``(k, n)``: the largest over their learned barrier points."""
        pts = self.model.barrier_points(states)[:, self.model.points.learned]
        return self.points(pts.reshape(-1, 2)).reshape(pts.shape[:-1]).max(axis=1)


def _quad(chol: Array | None, phi: Array) -> Array:
    """``phi_k' M^-1 phi_k`` for each column, with ``M = L L'`` given by its factor ``L``."""
    assert chol is not None
    v = sla.solve_triangular(chol, phi, lower=True, check_finite=False)
    return np.einsum("ij,ij->j", v, v)


def _bound_rows(program: SafetyProgram) -> tuple[Array, Array]:
    """The points and bounds of every bound row: safe/semisafe lower bounds, failure upper bounds
    and contacts (the barrier-condition rows bound a derivative, not ``h``, and are left out)."""
    points = np.vstack([program.lower.points, program.failure_rows.points, program.contact_points])
    bounds = np.concatenate(
        [program.lower.reward, program.failure_rows.reward, program.contact_rewards]
    )
    return points, bounds


def _factor(matrix: Array) -> Array:
    jitter = 1e-9 * float(np.mean(np.diag(matrix)))
    return np.asarray(
        sla.cholesky(matrix + jitter * np.eye(len(matrix)), lower=True, check_finite=False)
    )


def _coverage(model: SafetyModel, program: SafetyProgram, dataset: Dataset) -> Uncertainty:
    """How many runs came within ``sigma`` of each cell of a ``sigma / 2`` grid (one dilation
    per run, not per sample)."""
    samples = collect(dataset, program.barrier, ("safe", "semisafe", "failure"))
    sigma = model.sigma
    cell = sigma / 2.0
    origin = model.centers.min(axis=0) - 2.0 * sigma
    shape = (np.floor((model.centers.max(axis=0) + 2.0 * sigma - origin) / cell) + 1).astype(int)
    count = np.zeros((int(shape[1]), int(shape[0])))
    r = int(np.ceil(sigma / cell))
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = (dx * dx + dy * dy) * cell * cell <= sigma * sigma
    ij = np.clip(np.floor((samples.points - origin) / cell).astype(np.int64), 0, shape - 1)
    for run in np.unique(samples.run):
        occupied = np.zeros_like(count, dtype=bool)
        mine = ij[samples.run == run]
        occupied[mine[:, 1], mine[:, 0]] = True
        count += ndimage.binary_dilation(occupied, structure=disc)
    return Uncertainty("coverage", model, _runs=count, _origin=origin, _cell=cell)


def uncertainty_of(
    source: FitResult | SafetyModel,
    dataset: Dataset | None = None,
    *,
    measure: Measure = DEFAULT_MEASURE,
    samples: int = 4,
    seed: int = 0,
) -> Uncertainty:
    """The measure ``measure`` of a fit (module docstring), to evaluate with ``.points`` /
    ``.states``. ``source`` is a :class:`casl.FitResult`, or a model with the ``dataset`` it was
    fitted to (its program is then rebuilt, not solved)."""
    if measure not in MEASURES:
        raise InvalidConfig(f"unknown uncertainty measure {measure!r}; choose from {MEASURES}")
    if isinstance(source, FitResult):
        model, program, config = source.model, source.program, source.config
    else:
        if dataset is None:
            raise InvalidConfig(
                "an uncertainty of a stored model needs the dataset it was fitted to"
            )
        model = source  # it carries the settings it was fitted with
        config = FitConfig(**((model.info.get("fit") or {}).get("config") or {}))
        program = build_program(dataset, config)
    if measure == "density":
        points = np.vstack([program.lower.points, program.failures.points, program.contact_points])
        return Uncertainty(measure, model, _tree=cKDTree(points))
    if measure == "coverage":
        if dataset is None:
            raise InvalidConfig("the coverage measure needs the dataset (which run went where)")
        return _coverage(model, program, dataset)
    if measure == "bootstrap":
        if dataset is None:
            raise InvalidConfig("the bootstrap measure needs the dataset to resample")
        if samples < 2:
            raise InvalidConfig(f"the bootstrap needs at least 2 samples, got {samples}")
        rng = np.random.default_rng(seed)
        demos = dataset.demonstrations
        refits = []
        for _ in range(samples):
            pick = rng.integers(len(demos), size=len(demos))
            resampled = [
                demos[i].model_copy(update={"id": f"{demos[i].id}#{j}"}) for j, i in enumerate(pick)
            ]
            refits.append(fit(dataset.with_demonstrations(resampled), config).model)
        return Uncertainty(measure, model, _models=tuple(refits))
    gram = rbf_gram(model.centers, model.kernel_widths)
    prior = 2.0 * gram
    points, bounds = _bound_rows(program)
    if measure == "laplace":
        points = points[np.abs(model.h(points) - bounds) < BINDING]
    phi = rbf_features(points, model.centers, model.kernel_widths)
    precision = prior + (phi.T @ phi) / NOISE**2
    return Uncertainty(measure, model, _chol=_factor(precision), _prior_chol=_factor(prior))


def uncertainty(
    source: FitResult | SafetyModel,
    points: ArrayLike | None = None,
    *,
    states: ArrayLike | None = None,
    dataset: Dataset | None = None,
    measure: Measure = DEFAULT_MEASURE,
    samples: int = 4,
    seed: int = 0,
) -> Array:
    """The uncertainty of ``h`` at floor ``points (k, 2)`` or at ``states (k, n)``: ``(k,)``.

    ``measure`` and its options as in :func:`uncertainty_of` (module docstring); to evaluate one
    fit's measure many times, build it once with :func:`uncertainty_of`."""
    if (points is None) == (states is None):
        raise InvalidConfig("give either points or states")
    u = uncertainty_of(source, dataset, measure=measure, samples=samples, seed=seed)
    if points is not None:
        return u.points(points)
    assert states is not None
    return u.states(states)


__all__ = [
    "DEFAULT_MEASURE",
    "MEASURES",
    "Measure",
    "Uncertainty",
    "uncertainty",
    "uncertainty_of",
]
