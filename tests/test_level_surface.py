"""casl view's geometry: the h = level surface from marching cubes, the runs and the blame."""

from __future__ import annotations

import numpy as np
import pytest

import casl
from casl.core.errors import InvalidModel
from casl.drawing.level_surface import blame_points, level_grid, require_3d, run_segments


@pytest.fixture(scope="module")
def arm():
    data = casl.arm_dataset(seed=0)
    return casl.fit(data).model, data


def test_the_surface_lies_where_h_is_the_level(arm):
    model, data = arm
    grid = level_grid(model, data, resolution=40)
    for level in (0.0, 0.5):
        vertices, faces = grid.surface(level)
        assert len(faces) > 100 and faces.max() < len(vertices)
        # linear interpolation on a grid of ~2 cm: h at the vertices within a tenth of its range
        assert np.max(np.abs(model.h(vertices) - level)) < 0.1 * (grid.high - grid.low)
    assert len(grid.surface(grid.high + 1.0)[1]) == 0


def test_runs_and_blame_are_coloured(arm):
    model, data = arm
    segments, colors = run_segments(model, data)
    assert segments.shape == (sum(len(d) - 1 for d in data.demonstrations), 2, 3)
    assert {tuple(c) for c in colors[:, 0].tolist()} == {
        (34, 130, 118),
        (236, 132, 24),
        (110, 110, 110),
    }
    points, point_colors, blamed = blame_points(model, data)
    assert len(points) == sum(len(d) for d in data.failures)
    assert (point_colors[blamed] == (196, 42, 38)).all()
    assert (point_colors[~blamed] == (32, 92, 224)).all()


def test_a_floor_model_is_refused_with_where_to_see_it(paper_fit):
    with pytest.raises(InvalidModel, match=r"casl view draws a 3-D model.*casl serve"):
        require_3d(paper_fit.model)
