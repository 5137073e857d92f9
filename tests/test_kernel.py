"""RBF features and the lattice of centres."""

from __future__ import annotations

import numpy as np
import pytest

from casl.core.kernel import (
    lattice_centers,
    rbf_directional,
    rbf_features,
    rbf_features_sparse,
    rbf_gram,
    suggest_sigma,
)


def test_features_are_gaussians(rng):
    p, c = rng.random((4, 2)), rng.random((3, 2))
    expected = np.exp(-np.sum((p[:, None] - c[None]) ** 2, axis=2) / (2 * 0.3**2))
    np.testing.assert_allclose(rbf_features(p, c, 0.3), expected, rtol=1e-12)


def test_directional_derivative_matches_finite_difference(rng):
    p, v, c = rng.random((6, 2)), rng.normal(size=(6, 2)), rng.random((5, 2))
    eps = 1e-7
    numeric = (rbf_features(p + eps * v, c, 0.2) - rbf_features(p, c, 0.2)) / eps
    np.testing.assert_allclose(rbf_directional(p, v, c, 0.2), numeric, atol=1e-5)


def test_lattice_covers_data_and_stays_well_conditioned(rng):
    points = rng.random((2000, 2)) * [4.0, 3.0]  # a room in metres
    sigma = suggest_sigma(points)
    centers = lattice_centers(points, sigma)
    nearest = np.min(np.linalg.norm(points[:, None] - centers[None], axis=2), axis=1)
    assert (
        nearest.max() <= sigma * np.sqrt(0.5) + 1e-9
    )  # every sample within half a lattice diagonal
    eig = np.linalg.eigvalsh(rbf_gram(centers, sigma))
    assert eig.min() > 1e-4 * eig.max()


def test_centre_count_follows_area_not_sample_count(rng):
    path = np.column_stack([np.linspace(0, 1, 100), np.zeros(100)])
    dense = np.column_stack([np.linspace(0, 1, 10_000), np.zeros(10_000)])
    assert len(lattice_centers(path, 0.05)) == len(lattice_centers(dense, 0.05))


def test_sigma_scales_with_the_data():
    square = np.array([[0.0, 0.0], [1.0, 1.0]])
    assert suggest_sigma(square * 10) == 10 * suggest_sigma(square)


def test_sparse_features_are_the_dense_ones_without_the_entries_below_the_floor():
    rng = np.random.default_rng(4)
    centers = rng.uniform(0, 3, (60, 2))
    widths = np.where(rng.uniform(size=60) < 0.3, 0.1, 0.3)  # two widths, as with narrow centres
    points = np.vstack([rng.uniform(-0.5, 3.5, (200, 2)), centers[:5]])  # some on a centre
    dense = rbf_features(points, centers, widths)
    sparse = rbf_features_sparse(points, centers, widths, floor=1e-5)
    np.testing.assert_allclose(sparse.toarray(), np.where(dense >= 1e-5, dense, 0.0), atol=1e-14)
    assert sparse.nnz == np.count_nonzero(dense >= 1e-5) < dense.size
    assert rbf_features_sparse(np.zeros((0, 2)), centers, widths, floor=1e-5).shape == (0, 60)


@pytest.mark.parametrize("d", [3, 6])
def test_occupied_centers_are_one_per_occupied_cell_in_any_dimension(d, rng):
    from casl.core.kernel import occupied_centers

    points = rng.random((400, d))
    centres = occupied_centers(points, 0.25)
    cells = {tuple(c) for c in np.floor(points / 0.25).astype(int).tolist()}
    assert len(centres) == len(cells) <= len(points)  # never a bounding-box lattice
    assert {tuple(c) for c in np.floor(centres / 0.25).astype(int).tolist()} == cells
