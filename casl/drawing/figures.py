"""The paper-style figure of a fit: heat map of ``h``, its level sets, the runs and the blame."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.learner import FitResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def plot_fit(
    result: FitResult,
    dataset: Dataset,
    path: str | Path,
    *,
    bounds: tuple[float, float, float, float],
    obstacles: Sequence[tuple[float, float, float]] = (),
    title: str = "Learned safety value function h(x)",
    resolution: int = 300,
) -> None:
    """Write a PNG: ``h`` as a heat map, ``h = 0`` thick, other levels thin, runs coloured by
    reward, blamed failure samples (x) apart from exonerated ones (o), true circular ``obstacles``
    (cx, cy, r) outlined."""
    import matplotlib.pyplot as plt

    fig = fit_figure(
        result, dataset, bounds=bounds, obstacles=obstacles, title=title, resolution=resolution
    )
    fig.savefig(path)
    plt.close(fig)


def fit_figure(
    result: FitResult,
    dataset: Dataset,
    *,
    bounds: tuple[float, float, float, float],
    obstacles: Sequence[tuple[float, float, float]] = (),
    title: str = "Learned safety value function h(x)",
    resolution: int = 300,
) -> Figure:
    """:func:`plot_fit`'s figure, not yet written (the caller closes it). The title is the
    figure's, over the plot and both colour bars, so a long one is not cut at the edges."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    model = result.model
    if isinstance(model, SafetyModel):
        model.require_planar("the fit's figure")
    xmin, xmax, ymin, ymax = bounds
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, resolution), np.linspace(ymin, ymax, resolution))
    h = model.h(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
    fig, ax = plt.subplots(figsize=(7.2, 6.0), dpi=120)
    span = max(float(np.max(np.abs(h))), 1e-6)
    mesh = ax.pcolormesh(
        gx, gy, h, cmap="RdYlGn", norm=TwoSlopeNorm(0.0, -span, span), shading="auto"
    )
    fig.colorbar(mesh, ax=ax, label="h(x)")
    ax.contour(gx, gy, h, levels=[0.0], colors="k", linewidths=2.5)
    levels = sorted({round(d.reward, 6) for d in dataset.successes if d.reward > 0})
    if levels:
        ax.contour(gx, gy, h, levels=levels, colors="k", linewidths=0.6, alpha=0.6)
    rewards = np.array([d.reward for d in dataset.demonstrations])
    cmap = plt.get_cmap("viridis")
    lo, hi = float(rewards.min()), float(rewards.max())
    for demo in dataset.demonstrations:
        p = dataset.dynamics_model().barrier_map(demo.states)  # where the robot was (planar)
        colour = cmap((demo.reward - lo) / (hi - lo) if hi > lo else 0.5)
        ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.2, ls="--" if demo.is_failure else "-")
    credit = result.credit
    if credit.h.size:
        b, e = credit.blamed, credit.exonerated
        ax.scatter(
            credit.points[b, 0],
            credit.points[b, 1],
            marker="x",
            s=18,
            c="crimson",
            label="blamed failure sample",
            zorder=5,
        )
        ax.scatter(
            credit.points[e, 0],
            credit.points[e, 1],
            marker="o",
            s=14,
            facecolors="none",
            edgecolors="navy",
            label="exonerated failure sample",
            zorder=5,
        )
    for cx, cy, r in obstacles:
        ax.add_patch(
            plt.Circle((cx, cy), r, fill=False, ec="magenta", lw=2, ls=":", label="true obstacle")
        )
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=ax, label="run reward")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    fig.suptitle(title, fontsize=11)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    return fig
