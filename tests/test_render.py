"""casl.drawing.render: the grid, colours, marching-squares contours and user levels the app
draws."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from casl.drawing import render


def disc_h(points: np.ndarray) -> np.ndarray:
    """h = distance to (1, 1) minus 0.5: negative inside a disc of radius 0.5."""
    return np.hypot(points[:, 0] - 1.0, points[:, 1] - 1.0) - 0.5


def test_floor_grid_covers_bounds_with_cell_centres():
    xs, ys = render.floor_grid((0, 4, -1, 1), 0.1)
    assert len(xs) == 40 and len(ys) == 20
    assert xs[0] == pytest.approx(0.05) and xs[-1] == pytest.approx(3.95)
    assert ys[0] == pytest.approx(-0.95) and ys[-1] == pytest.approx(0.95)


def test_floor_grid_coarsens_to_stay_under_max_cells():
    xs, ys = render.floor_grid((0, 100, 0, 100), 0.01, max_cells=10_000)
    assert len(xs) * len(ys) <= 10_201


@pytest.mark.parametrize("bounds", [(1, 0, 0, 1), (0, 1, 2, 2)])
def test_floor_grid_rejects_empty_bounds(bounds):
    with pytest.raises(ValueError):
        render.floor_grid(bounds, 0.1)


def test_evaluate_grid_rows_are_y_and_columns_x():
    xs = np.array([0.0, 1.0, 2.0])
    ys = np.array([10.0, 20.0])
    H = render.evaluate_grid(lambda p: p[:, 0] + 100 * p[:, 1], xs, ys, chunk=2)
    assert H.shape == (2, 3)
    np.testing.assert_allclose(H, [[1000, 1001, 1002], [2000, 2001, 2002]])


def test_rbf_grid_matches_the_model_pointwise(paper_fit):
    model = paper_fit.model
    xs, ys = render.floor_grid((0, 1, 0, 1), 0.05)
    fast = render.rbf_grid(model.centers, model.theta, model.kernel_widths, model.bias, xs, ys)
    np.testing.assert_allclose(fast, render.evaluate_grid(model.h, xs, ys), atol=1e-10)


def test_rbf_grid_on_a_lattice_equals_one_product_over_every_centre(rng):
    """A fit's centres (a lattice of one width, a finer one, and scattered frontier centres)
    summed over their distinct x and y give the one product over every centre."""
    gx, gy = np.meshgrid(np.arange(-1.0, 9.0, 0.3), np.arange(0.5, 7.0, 0.3))
    main = np.column_stack([gx.ravel(), gy.ravel()])
    main = main[rng.random(len(main)) < 0.6]  # a lattice with holes, as lattice_centers keeps
    fine = np.column_stack(
        [g.ravel() for g in np.meshgrid(np.arange(3, 4, 0.1), np.arange(2, 3, 0.1))]
    )
    scattered = rng.uniform(0.0, 8.0, size=(40, 2))  # not a lattice: the one product
    centers = np.vstack([main, fine, scattered])
    widths = np.concatenate([np.full(len(main), 0.3), np.full(len(fine), 0.1), np.full(40, 0.15)])
    theta = rng.normal(size=len(centers))
    xs, ys = render.floor_grid((0, 8, 0, 7), 0.04)
    fast = render.rbf_grid(centers, theta, widths, -0.1, xs, ys)
    np.testing.assert_allclose(
        fast, render.rbf_grid_direct(centers, theta, widths, -0.1, xs, ys), atol=1e-12
    )
    one = render.rbf_grid(main, theta[: len(main)], 0.3, 0.2, xs, ys)  # one width, as a float
    np.testing.assert_allclose(
        one, render.rbf_grid_direct(main, theta[: len(main)], 0.3, 0.2, xs, ys), atol=1e-12
    )


def test_colorize_puts_largest_y_on_the_first_row_and_colours_by_sign():
    H = np.array([[-1.0, -1.0], [1.0, 1.0]])  # row 0 is the lower y: unsafe
    img = render.colorize(H)
    assert img.shape == (2, 2, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[1, 0], render.UNSAFE_DARK)  # bottom row of the image
    np.testing.assert_array_equal(img[0, 0], render.SAFE_DARK)
    zero = render.colorize(np.zeros((1, 1)))
    np.testing.assert_array_equal(zero[0, 0], render.ZERO_WHITE)


def test_colorize_scale_is_robust_and_explicit_scale_saturates():
    H = np.array([[0.1, 0.2, 100.0]])
    img = render.colorize(H, safe_scale=0.2)
    np.testing.assert_array_equal(img[0, 1], render.SAFE_DARK)
    np.testing.assert_array_equal(img[0, 2], render.SAFE_DARK)
    assert not np.array_equal(img[0, 0], render.SAFE_DARK)
    with pytest.raises(ValueError):
        render.colorize(H, safe_scale=0.0)


def test_colorize_draws_non_finite_values_grey():
    img = render.colorize(np.array([[np.nan, 1.0]]))
    np.testing.assert_array_equal(img[0, 0], (128, 128, 128))


def test_contour_of_a_disc_lies_on_its_circle():
    xs, ys = render.floor_grid((0, 2, 0, 2), 0.02)
    H = render.evaluate_grid(disc_h, xs, ys)
    segments = render.contour_segments(H, xs, ys, 0.0)
    assert segments.shape[1:] == (2, 2)
    radius = np.hypot(segments[..., 0] - 1.0, segments[..., 1] - 1.0)
    np.testing.assert_allclose(radius, 0.5, atol=2e-3)
    # closed curve: total length is the circumference
    length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1).sum()
    assert length == pytest.approx(2 * np.pi * 0.5, rel=0.01)


def test_contour_at_another_level_is_another_circle():
    xs, ys = render.floor_grid((0, 2, 0, 2), 0.02)
    H = render.evaluate_grid(disc_h, xs, ys)
    segments = render.contour_segments(H, xs, ys, 0.25)
    radius = np.hypot(segments[..., 0] - 1.0, segments[..., 1] - 1.0)
    np.testing.assert_allclose(radius, 0.75, atol=2e-3)


def test_contour_without_crossing_is_empty():
    xs, ys = np.arange(5.0), np.arange(4.0)
    assert render.contour_segments(np.ones((4, 5)), xs, ys).shape == (0, 2, 2)


def test_contour_of_a_saddle_gives_two_segments_paired_by_the_centre():
    xs, ys = np.array([0.0, 1.0]), np.array([0.0, 1.0])
    H = np.array([[1.0, -1.0], [-1.0, 1.0]])  # v0, v2 above; v1, v3 below; mean 0 -> above
    segments = render.contour_segments(H, xs, ys)
    assert segments.shape == (2, 2, 2)
    # the above corners (0, 0) and (1, 1) stay connected: each segment cuts off a below corner
    mids = segments.mean(axis=1)
    corners = {tuple(np.round(m)) for m in mids}
    assert corners == {(1.0, 0.0), (0.0, 1.0)}


def test_contour_rejects_mismatched_grid():
    with pytest.raises(ValueError):
        render.contour_segments(np.zeros((3, 3)), np.arange(4.0), np.arange(3.0))


def test_user_levels_pick_the_comfort_boundary_when_some_runs_are_too_close():
    levels = render.user_levels(
        ["failure", "semisafe", "safe", "safe", "safe"], [-0.5, 0.1, 0.55, 1.0, 1.5]
    )
    assert levels.comfort == pytest.approx(0.55)
    assert levels.levels == (0.1, 1.0, 1.5)


def test_user_levels_without_semisafe_runs_have_no_comfort_boundary():
    levels = render.user_levels(["safe", "safe", "failure"], [0.2, 0.9, -0.5])
    assert levels.comfort is None
    assert levels.levels == (0.2, 0.9)


def test_user_levels_are_thinned_to_max_levels_keeping_the_ends():
    rewards = np.linspace(0.1, 1.5, 10).tolist()
    levels = render.user_levels(["safe"] * 10, rewards, max_levels=3)
    assert len(levels.levels) == 3
    assert levels.levels[0] == pytest.approx(0.1) and levels.levels[-1] == pytest.approx(1.5)


def test_reward_colors_mark_failures_and_order_successes():
    colors = render.reward_colors([-0.5, 0.1, 1.5])
    np.testing.assert_array_equal(colors[0], render.FAILURE_COLOR)
    np.testing.assert_array_equal(colors[1], render._REWARD_RAMP[0])
    np.testing.assert_array_equal(colors[2], render._REWARD_RAMP[-1])
    assert colors.dtype == np.uint8


def test_decimate_keeps_ends_and_one_point_per_step_of_path():
    p = np.column_stack([np.linspace(0, 1, 101), np.zeros(101)])
    kept = render.decimate(p, 0.1)
    assert kept[0, 0] == 0.0 and kept[-1, 0] == 1.0
    assert len(kept) in (11, 12)
    assert np.all(np.diff(kept[:-1, 0]) >= 0.1 - 0.01 - 1e-12)  # within one sample of the step


def test_decimate_keeps_a_chair_at_rest_as_one_point():
    p = np.vstack([np.zeros((50, 2)), [[1.0, 0.0]]])
    kept = render.decimate(p, 0.05)
    np.testing.assert_array_equal(kept, [[0.0, 0.0], [1.0, 0.0]])


def test_polyline_segments_join_consecutive_points_at_height():
    segments = render.polyline_segments([[0, 0], [1, 0], [1, 1]], z=0.2)
    assert segments.shape == (2, 2, 3) and segments.dtype == np.float32
    np.testing.assert_allclose(segments[1], [[1, 0, 0.2], [1, 1, 0.2]])
    assert render.polyline_segments([[0, 0]]).shape == (0, 2, 3)
    np.testing.assert_allclose(render.lift(np.zeros((1, 2, 2)), 0.5)[0, :, 2], 0.5)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), still=st.floats(0.0, 0.6))
def test_decimator_reads_only_new_points_and_gives_what_decimate_gives(seed, still):
    """The live trail's incremental decimation, called as the tick calls it (a growing path,
    with stretches where the chair stands still), and after a new run from the same start."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.02, (int(rng.integers(1, 400)), 2))
    steps[rng.random(len(steps)) < still] = 0.0
    path = np.cumsum(steps, axis=0)
    decimator = render.Decimator(0.05)
    n = 1
    while n <= len(path):
        assert np.array_equal(decimator.update(path[:n]), render.decimate(path[:n], 0.05))
        n += int(rng.integers(1, 25))
    other = path.copy()
    other[1:] += 0.3  # another run from the same first point
    assert np.array_equal(decimator.update(other), render.decimate(other, 0.05))
