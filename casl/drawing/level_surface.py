"""A 3-D model's level sets as triangle meshes, and its runs and blame as coloured points: what
``casl view`` draws (the drawing itself is the app's, :mod:`app.view`).

``h`` is sampled once on a grid over the data's box (a margin of two widths round it), and the
surface ``{h = level}`` of any level comes from scikit-image's marching cubes
(:func:`skimage.measure.marching_cubes`) on that grid, so a slider over the level redraws at once.
Only 3-D models: the floor's ``h`` is drawn by the app and ``casl paper``, and beyond three
coordinates there is no surface to draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from casl.core.errors import InvalidModel
from casl.core.kernel import Array
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset

LABEL_COLORS: dict[str, tuple[int, int, int]] = {
    "safe": (34, 130, 118),  # the app's teal
    "semisafe": (236, 132, 24),  # orange: daring
    "failure": (110, 110, 110),  # grey: a failed run's path (its blame is drawn apart)
}
BLAMED_COLOR = (196, 42, 38)  # red, as the app's blamed samples
EXONERATED_COLOR = (32, 92, 224)  # blue


@dataclass(frozen=True)
class LevelGrid:
    """``h`` on a grid: ``values[i, j, k] = h(xs[i], ys[j], zs[k])``."""

    xs: Array
    ys: Array
    zs: Array
    values: Array

    @property
    def low(self) -> float:
        return float(self.values.min())

    @property
    def high(self) -> float:
        return float(self.values.max())

    def surface(self, level: float = 0.0) -> tuple[Array, NDArray[np.int64]]:
        """Vertices ``(v, 3)`` and triangles ``(f, 3)`` of ``{h = level}`` (none if ``h`` never
        crosses it on the grid)."""
        from skimage.measure import marching_cubes  # loaded when a surface is asked for

        if not self.low < level < self.high:
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        steps = [float(a[1] - a[0]) for a in (self.xs, self.ys, self.zs)]
        verts, faces, _, _ = marching_cubes(self.values, level=level, spacing=tuple(steps))
        origin = np.array([self.xs[0], self.ys[0], self.zs[0]])
        return verts + origin, faces.astype(np.int64)


def require_3d(model: SafetyModel) -> None:
    """Refuse a model whose ``h`` is not on 3 coordinates, saying what draws it instead."""
    if model.dim == 2:
        raise InvalidModel(
            "casl view draws a 3-D model; this h is on a floor: see it in the app (casl serve) "
            "or casl paper's figure"
        )
    if model.dim != 3:
        raise InvalidModel(f"casl view draws a 3-D model; this h has {model.dim} coordinates")


def view_box(model: SafetyModel, dataset: Dataset | None = None) -> tuple[Array, Array]:
    """``(lo, hi)`` of what to draw: the runs' barrier points (else the centres), two widths
    round."""
    if dataset is not None and dataset.demonstrations:
        points = np.concatenate(
            [model.barrier_points(d.states).reshape(-1, model.dim) for d in dataset.demonstrations]
        )
    else:
        points = model.centers
    margin = 2.0 * model.sigma
    return points.min(axis=0) - margin, points.max(axis=0) + margin


def level_grid(
    model: SafetyModel, dataset: Dataset | None = None, *, resolution: int = 48
) -> LevelGrid:
    """``h`` on a ``resolution``-a-side grid over :func:`view_box`."""
    require_3d(model)
    lo, hi = view_box(model, dataset)
    xs, ys, zs = (np.linspace(lo[i], hi[i], resolution) for i in range(3))
    grid = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    return LevelGrid(xs, ys, zs, model.h(grid).reshape(len(xs), len(ys), len(zs)))


def run_segments(model: SafetyModel, dataset: Dataset) -> tuple[Array, Array]:
    """Every run as line segments ``(s, 2, 3)`` through its barrier points, coloured by its label
    ``(s, 2, 3)`` (uint8)."""
    segments, colors = [], []
    for demo in dataset.demonstrations:
        p = model.barrier_points(demo.states)[:, 0]
        seg = np.stack([p[:-1], p[1:]], axis=1)
        segments.append(seg)
        colors.append(np.broadcast_to(LABEL_COLORS[demo.label], seg.shape))
    if not segments:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3), dtype=np.uint8)
    return np.concatenate(segments), np.concatenate(colors).astype(np.uint8)


def blame_points(
    model: SafetyModel, dataset: Dataset
) -> tuple[Array, NDArray[np.uint8], NDArray[np.bool_]]:
    """The failure samples ``(k, 3)`` with their colours (red blamed, blue exonerated) and the
    blamed mask, as the model reads them (:func:`casl.credit_of`)."""
    from casl.learner import credit_of

    credit = credit_of(model, dataset)
    colors = np.where(credit.blamed[:, None], BLAMED_COLOR, EXONERATED_COLOR).astype(np.uint8)
    return credit.points, colors, credit.blamed


__all__ = [
    "BLAMED_COLOR",
    "EXONERATED_COLOR",
    "LABEL_COLORS",
    "LevelGrid",
    "blame_points",
    "level_grid",
    "require_3d",
    "run_segments",
    "view_box",
]
