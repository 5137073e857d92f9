"""How well a fitted ``h`` matches the ground truth of a scenario whose obstacles are known.

Used by the tests, the benchmarks and ``casl paper``. The ground truth enters only as a signed
clearance function (negative inside an obstacle); the learner never sees it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from casl.core.kernel import Array
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.learner import FitResult

Clearance = Callable[[Array], Array]


def _learned_points(model: SafetyModel, states: np.ndarray) -> np.ndarray:
    """The points of ``states`` the fit read: ``(k * K, d)``."""
    return model.barrier_points(states)[:, model.points.learned].reshape(-1, model.dim)


def _points_of(model: SafetyModel, dataset: Dataset, labels: tuple[str, ...]) -> Array:
    demos = [d for d in dataset.demonstrations if d.label in labels]
    if not demos:
        return np.zeros((0, model.dim))
    return np.concatenate([_learned_points(model, d.states) for d in demos])


def _min_distance(points: Array, to: Array) -> Array:
    """Distance from each of ``points`` to the nearest of ``to`` (a k-d tree query)."""
    if len(to) == 0:
        return np.full(len(points), np.inf)
    distance, _ = cKDTree(to).query(points)
    return np.asarray(distance, dtype=float)


def evaluate_fit(
    result: FitResult,
    dataset: Dataset,
    clearance: Clearance,
    *,
    bounds: tuple[float, ...],
    resolution: int = 200,
    near_obstacle: float = 0.03,
    on_path: float = 0.03,
    far_from_obstacle: float = 0.1,
    near_data: float = 0.1,
    shared_within: float = 0.02,
) -> dict[str, float]:
    """Credit-assignment and safe-set figures of the issues' targets (fractions in [0, 1]).

    ``bounds`` = (xmin, xmax, ymin, ymax[, zmin, zmax, ...]) of the evaluation grid, one pair per
    coordinate of ``h`` (``resolution`` points a side); distances in the data's units.
    ``shared_with_safe_exonerated``: of the failure samples that a safe-labelled run passed
    within ``shared_within``, the fraction kept at ``h >= 0``."""
    model = result.model
    assert isinstance(model, SafetyModel)
    credit = result.credit
    metrics: dict[str, float] = {}
    if credit.contact_h.size:
        metrics["contacts_blamed"] = float(np.mean(credit.contacts_blamed))
    success_points = _points_of(model, dataset, ("safe", "semisafe"))
    if len(success_points):
        metrics["success_samples_safe"] = float(np.mean(model.h(success_points) >= 0))
    for label in ("safe", "semisafe"):
        points = _points_of(model, dataset, (label,))
        if len(points):
            metrics[f"{label}_samples_safe"] = float(np.mean(model.h(points) >= 0))
    safe_points = _points_of(model, dataset, ("safe",))
    if credit.h.size and len(safe_points):
        shared_safe = _min_distance(credit.points, safe_points) <= shared_within
        if np.any(shared_safe):
            metrics["shared_with_safe_exonerated"] = float(np.mean(credit.exonerated[shared_safe]))
    if credit.h.size:
        fail_clear = clearance(credit.points)
        near = fail_clear <= near_obstacle
        if np.any(near):
            metrics["near_obstacle_blamed"] = float(np.mean(credit.blamed[near]))
        shared = (_min_distance(credit.points, success_points) <= on_path) & (
            fail_clear > far_from_obstacle
        )
        if np.any(shared):
            metrics["on_safe_path_exonerated"] = float(np.mean(credit.exonerated[shared]))
        metrics["failure_samples"] = float(credit.h.size)
    axes = [
        np.linspace(lo, hi, resolution) for lo, hi in zip(bounds[::2], bounds[1::2], strict=True)
    ]
    grid = np.column_stack([g.ravel() for g in np.meshgrid(*axes)])
    unsafe = model.h(grid) < 0
    inside = clearance(grid) < 0
    if np.any(inside):
        metrics["obstacle_covered"] = float(np.mean(unsafe[inside]))
        metrics["iou"] = float(np.sum(unsafe & inside)) / max(int(np.sum(unsafe | inside)), 1)
    all_points = np.concatenate([_learned_points(model, d.states) for d in dataset.demonstrations])
    free_near = (~inside) & (_min_distance(grid, all_points) <= near_data)
    if np.any(free_near):
        metrics["free_near_data_unsafe"] = float(np.mean(unsafe[free_near]))
    return metrics
