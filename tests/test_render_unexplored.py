"""casl.drawing.render's unexplored space: cells far from every sample, drawn hatched grey."""

from __future__ import annotations

import numpy as np

from casl.drawing import render


def test_explored_is_within_the_radius_of_some_sample():
    xs = np.linspace(0.0, 4.0, 41)
    ys = np.linspace(0.0, 2.0, 21)
    points = np.array([[1.0, 1.0], [3.0, 1.0]])
    mask = render.explored_mask(xs, ys, points, 0.5)
    gx, gy = np.meshgrid(xs, ys)
    exact = (
        np.min(np.hypot(gx[..., None] - points[:, 0], gy[..., None] - points[:, 1]), axis=-1) <= 0.5
    )
    assert mask.shape == (21, 41)
    assert np.array_equal(mask, exact)


def test_thinning_dense_samples_moves_the_edge_inward_by_at_most_a_cell_diagonal(rng):
    xs = ys = np.linspace(0.0, 3.0, 61)
    points = rng.uniform(1.0, 2.0, size=(5000, 2))
    mask = render.explored_mask(xs, ys, points, 0.4)
    gx, gy = np.meshgrid(xs, ys)
    d = np.min(
        np.hypot(
            gx[..., None] - points[None, None, ::7, 0], gy[..., None] - points[None, None, ::7, 1]
        ),
        axis=-1,
    )
    assert mask[d <= 0.25].all()  # within radius - (radius / 4) sqrt 2 of a sample: explored
    far = (
        np.min(np.hypot(gx[..., None] - points[:, 0], gy[..., None] - points[:, 1]), axis=-1) > 0.4
    )
    assert not mask[far].any()  # never explored beyond the radius


def test_no_samples_means_nothing_explored():
    assert not render.explored_mask([0.0, 1.0], [0.0, 1.0], np.zeros((0, 2)), 1.0).any()


def test_hatch_marks_only_unexplored_cells_and_flips_rows_like_colorize():
    image = np.full((4, 6, 3), 200, np.uint8)
    explored = np.zeros((4, 6), bool)
    explored[0, :] = True  # row 0 of H is the smallest y: the image's last row
    out = render.shade_unexplored(image, explored)
    assert np.array_equal(out[-1], image[-1])
    assert not np.array_equal(out[:-1], image[:-1])
    assert (out[:-1] == (120, 120, 116)).all(axis=-1).any()


def test_nearest_sample_mask_equals_the_row_loop_reference(rng):
    xs = np.linspace(-0.3, 6.3, 167)
    ys = np.linspace(-0.2, 4.2, 111)
    points = np.vstack(
        [
            rng.uniform(0.0, 6.0, size=(3000, 2)),
            np.column_stack([np.arange(6.0), np.full(6, 2.0)]),  # grid points at exactly the radius
        ]
    )
    for radius in (0.25, 0.4, 1.0):
        fast = render.explored_mask(xs, ys, points[:: int(40 * radius)], radius)
        assert np.array_equal(
            fast, render.explored_mask_rows(xs, ys, points[:: int(40 * radius)], radius)
        )
    on_edge = render.explored_mask([0.0, 1.0, 2.0], [0.0], np.array([[1.0, 1.0]]), 1.0)
    assert on_edge.tolist() == [[False, True, False]]  # exactly at the radius counts as explored
