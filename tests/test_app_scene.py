"""app.scene's shapes (no viser client): the arrowhead that shows which way a chair faces."""

from __future__ import annotations

import numpy as np
import pytest

from app.scene import arrowhead


def outline_angles(vertices: np.ndarray) -> np.ndarray:
    """The interior angle [deg] at each vertex of a closed outline (x, y)."""
    p = vertices[:, :2].astype(float)
    before, after = np.roll(p, 1, axis=0) - p, np.roll(p, -1, axis=0) - p
    cos = np.einsum("ij,ij->i", before, after) / (
        np.linalg.norm(before, axis=1) * np.linalg.norm(after, axis=1)
    )
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@pytest.mark.parametrize("length", [0.315, 0.22, 0.18])  # the chair's and ghost's, starts, legend
def test_the_arrowhead_points_along_x_and_its_tip_is_its_one_sharp_corner(length):
    """A triangle wider than long (the chair's and the ghost's, before) has its sharpest corners
    at the back, and reads as pointing sideways; the tip must be the sharpest corner."""
    vertices, faces = arrowhead(length)
    assert vertices[0].tolist() == pytest.approx([length / 2, 0.0, 0.0])
    assert vertices[:, 0].max() == pytest.approx(length / 2)  # nothing lies ahead of the tip
    angles = outline_angles(vertices)
    assert angles[0] < 60.0 and angles[0] < angles[1:].min()
    assert faces.max() < len(vertices)
