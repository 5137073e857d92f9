"""The training data's margins under a model: every sample's constraint value and the worst of
each kind (what :func:`casl.margins` and ``casl verify --dataset`` report)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from casl.core.kernel import Array, row_blocks, tensor_grids
from casl.core.model import SafetyModel

POINTS_PER_BLOCK = 16384  # points whose factors are held at once (bounded memory)


def _h(model: SafetyModel, points: Array) -> Array:
    """``model.h(points)``, by the lattice where each width's centres lie on a grid of columns
    ``X_a`` and rows ``Y_b`` (the learner's lattices): ``h(p) - b = sum_b (e_x(p) Theta)_b
    e_y(p)_b`` with ``e_x(p)_a = exp(-(p_x - X_a)^2 / 2 sigma^2)``, one exponential per column
    and row rather than per centre (a 20-run dataset has some 10^5 points to evaluate). Equal to
    ``model.h`` to rounding; ``model.h`` itself where some width's centres are scattered."""
    p = np.asarray(points, float).reshape(-1, 2)
    widths = model.kernel_widths
    grids = tensor_grids(model.centers, model.theta, widths)
    if grids is None or any(
        len(xs) * len(ys) > 4 * np.count_nonzero(widths == sigma) for sigma, xs, ys, _ in grids
    ):
        return model.h(p)  # scattered (or two centres at one place): the dense sum
    out = np.full(len(p), float(model.bias))
    for rows in row_blocks(len(p), POINTS_PER_BLOCK):
        x, y = p[rows, :1], p[rows, 1:]
        for sigma, xs, ys, theta in grids:
            k = -2.0 * sigma * sigma
            ex, ey = np.exp((x - xs) ** 2 / k), np.exp((y - ys) ** 2 / k)
            out[rows] += np.einsum("nb,nb->n", ex @ theta, ey)
    return out


@dataclass(frozen=True)
class Worst:
    """The sample of one kind with the least margin."""

    kind: str
    margin: float
    run: str
    sample: int
    point: tuple[float, float]


@dataclass(frozen=True, eq=False)
class Margins:
    """Every training sample's constraint value (``>= 0``: met), by kind.

    ``safe``/``semisafe``: ``h(p) - r`` at every learned point of every sample of those runs;
    ``condition``: the fit's barrier condition ``grad h . pdot + alpha_fit h - gamma_dyn`` on the
    semisafe samples; ``contact``: ``-h`` at each failed run's contact (blamed when ``> 0``)."""

    values: dict[str, Array]
    worst: dict[str, Worst | None]

    def summary(self) -> dict[str, Any]:
        return {
            kind: {
                "samples": len(self.values[kind]),
                "met": int(np.sum(self.values[kind] >= 0)),
                "worst": None
                if w is None
                else {"margin": w.margin, "run": w.run, "sample": w.sample, "point": list(w.point)},
            }
            for kind, w in self.worst.items()
        }

    def describe(self) -> str:
        parts = []
        for kind, w in self.worst.items():
            n = len(self.values[kind])
            met = int(np.sum(self.values[kind] >= 0))
            at = "" if w is None or w.sample < 0 else f" #{w.sample}"
            where = "" if w is None else f", worst {w.margin:+.3f} ({w.run}{at})"
            parts.append(f"{kind} {met}/{n} met{where}")
        return "margins: " + "; ".join(parts)


def margins(model: SafetyModel, dataset: Any = None) -> Margins:
    """The training data's margins under ``model`` (:class:`Margins`): ``dataset`` is the
    :class:`casl.Dataset` it was fitted on. ``alpha`` and ``gamma_dyn`` of the fit come from the
    model file's ``fit.config`` (the paper's defaults if absent). Without ``dataset``, the
    contacts the model file's ``evidence`` records, alone."""
    from casl.learner.rows import Barrier, collect, contacts

    if dataset is None:
        failures = [
            f
            for f in (model.info.get("evidence") or {}).get("failures", [])
            if len(f.get("contact") or []) == 2
        ]
        points = np.array([f["contact"] for f in failures], float).reshape(-1, 2)
        margin = -_h(model, points) if len(points) else np.zeros(0)
        i = int(np.argmin(margin)) if len(margin) else -1
        worst_contact = (
            None
            if i < 0
            else Worst(
                "contact", float(margin[i]), str(failures[i].get("id")), -1, tuple(points[i])
            )
        )
        return Margins({"contact": margin}, {"contact": worst_contact})

    fit_cfg = (model.info.get("fit") or {}).get("config") or {}
    alpha = float(fit_cfg.get("alpha", 1.0))
    gamma = float(fit_cfg.get("gamma_dyn", 0.1))
    barrier = Barrier(model.dynamics_model(), model.points)
    demos = dataset.demonstrations
    values: dict[str, Array] = {}
    worst: dict[str, Worst | None] = {}

    def record(kind: str, margin: Array, label: str, s: Any) -> None:
        values[kind] = margin
        if not len(margin):
            worst[kind] = None
            return
        i = int(np.argmin(margin))
        runs = [d for d in demos if d.label == label]
        worst[kind] = Worst(
            kind, float(margin[i]), runs[s.run[i]].id, int(s.sample[i]), tuple(s.points[i])
        )

    for label in ("safe", "semisafe"):
        s = collect(dataset, barrier, (label,))
        record(label, _h(model, s.points) - s.reward if len(s) else np.zeros(0), label, s)
    s = collect(dataset, barrier, ("semisafe",))
    cond = (
        np.einsum("kp,kp->k", model.grad(s.points), s.velocity)
        + alpha * _h(model, s.points)
        - gamma
        if len(s)
        else np.zeros(0)
    )
    record("condition", cond, "semisafe", s)
    points, _ = contacts(dataset, barrier)
    failed = dataset.failures
    contact = -_h(model, points) if len(points) else np.zeros(0)
    values["contact"] = contact
    if len(contact):
        i = int(np.argmin(contact))
        worst["contact"] = Worst("contact", float(contact[i]), failed[i].id, -1, tuple(points[i]))
    else:
        worst["contact"] = None
    return Margins(values, worst)
