import math

import numpy as np
import pytest

from casl.core.barrier import BarrierPoints
from casl.core.dynamics import Unicycle
from casl.core.kernel import lattice_centers
from casl.core.local_kernel import LocalKernel
from casl.core.model import SafetyModel

UNICYCLE = Unicycle()
REACH = 0.65  # the footprint's farthest barrier point from the axle: lookahead + radius


def lattice_model(*, fine=False, stray=0, seed=0):
    """Centres as the learner places them: a lattice of one width over a random walk's points,
    with ``fine`` a second, narrower lattice round two places and ``stray`` centres off any
    lattice; random weights."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.15, (200, 2)), axis=0) + 3.0
    centres = [lattice_centers(walk, 0.3)]
    widths = [np.full(len(centres[0]), 0.3)]
    if fine:
        narrow = lattice_centers(walk[[50, 120]], 0.1, margin=2.5, reach=2.5)
        centres.append(narrow)
        widths.append(np.full(len(narrow), 0.1))
    if stray:
        centres.append(rng.uniform(walk.min(axis=0), walk.max(axis=0), (stray, 2)))
        widths.append(np.full(stray, 0.25))
    c = np.vstack(centres)
    return SafetyModel(
        sigma=0.3,
        centers=c,
        theta=rng.normal(0.0, 1.0, len(c)),
        bias=-0.2,
        dynamics="unicycle",
        widths=np.concatenate(widths),
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )


def states_near(model, n, seed=1):
    rng = np.random.default_rng(seed)
    lo, hi = model.centers.min(axis=0) - 1.0, model.centers.max(axis=0) + 1.0
    return rng.uniform([*lo, -math.pi], [*hi, math.pi], (n, 3))


def cutoff_bound(model):
    """What the centres beyond the cutoff may add: 1.6e-8 |theta| each (and their gradient)."""
    return 1.6e-8 * float(np.abs(model.theta).sum()) / min(1.0, float(model.kernel_widths.min()))


@pytest.mark.parametrize(
    "kind", [dict(), dict(fine=True), dict(stray=40), dict(fine=True, stray=40)]
)
def test_h_and_gradient_near_the_chair_equal_the_full_sum(kind):
    model = lattice_model(**kind)
    kernel = LocalKernel(model, reach=REACH)
    expected_lattices = 1 + bool(kind.get("fine"))
    assert len(kernel._lattices) == expected_lattices  # the learner's centres lie on lattices
    assert (kernel._rest is None) == (not kind.get("stray"))
    rng = np.random.default_rng(2)
    for x in states_near(model, 60):
        points = x[:2] + rng.uniform(-0.46, 0.46, (9, 2))  # within reach of the chair
        hg = kernel.evaluate(np.ascontiguousarray(points.T), float(x[0]), float(x[1]))
        np.testing.assert_allclose(hg[0], model.h(points), rtol=0, atol=cutoff_bound(model))
        np.testing.assert_allclose(hg[1:].T, model.grad(points), rtol=0, atol=cutoff_bound(model))


@pytest.mark.parametrize("kind", [dict(), dict(fine=True, stray=40)])
def test_footprint_rows_are_the_gradient_along_the_heading_and_sideways(kind):
    """The rows straight from the full sums: grad h . (cos, sin), l grad h . (-sin, cos), h."""
    model = lattice_model(**kind)
    kernel = LocalKernel(model, reach=REACH)
    pts = model.points
    ahead, rims = pts.anchors[:, 0], pts.rims
    layout = kernel.footprint(ahead, rims)
    for x in states_near(model, 60, seed=3):
        cos, sin = math.cos(x[2]), math.sin(x[2])
        rows = kernel.footprint_rows(layout, float(x[0]), float(x[1]), cos, sin)
        floor = model.barrier_points(x[None])[0]
        grad = model.grad(floor)
        expected = np.column_stack(
            [grad @ (cos, sin), ahead * (grad @ (-sin, cos)), model.h(floor) - model.bias]
        )
        np.testing.assert_allclose(rows, expected, rtol=0, atol=1e-9 + cutoff_bound(model))


def test_far_from_every_centre_only_the_bias_is_left():
    model = lattice_model()
    kernel = LocalKernel(model, reach=REACH)
    far = model.centers.max(axis=0) + 50.0
    hg = kernel.evaluate(np.array([[far[0]], [far[1]]]), float(far[0]), float(far[1]))
    np.testing.assert_array_equal(hg[:, 0], [model.bias, 0.0, 0.0])


def test_centres_off_a_lattice_are_summed_directly():
    rng = np.random.default_rng(4)
    jittered = lattice_centers(rng.uniform(0, 3, (50, 2)), 0.3) + rng.normal(0, 1e-4, (1, 2))
    jittered[0] += 1e-3  # one node off the lattice: no lattice at all for this width
    model = SafetyModel(sigma=0.3, centers=jittered, theta=rng.normal(size=len(jittered)), bias=0.0)
    kernel = LocalKernel(model, reach=0.0)
    assert kernel._lattices == [] and kernel._rest is not None
    p = np.array([[1.0], [1.5]])
    np.testing.assert_allclose(kernel.evaluate(p, 1.0, 1.5)[0], model.h(p.T), atol=1e-7)


@pytest.mark.parametrize(
    "kind", [dict(), dict(fine=True), dict(stray=40), dict(fine=True, stray=40)]
)
def test_one_point_is_evaluates_sum_bit_for_bit(kind):
    """``LocalKernel.point`` (the single integrator's filter step) makes the same operations
    as :meth:`evaluate` on one point, so the same numbers, near the centres and far from all."""
    model = lattice_model(**kind)
    kernel = LocalKernel(model, reach=0.0)
    rng = np.random.default_rng(2)
    for x, y, _ in [*states_near(model, 300), (1e9, -1e9, 0.0)]:
        px, py = x + rng.uniform(-1e-3, 1e-3), y  # both read the window round (x, y)
        expected = kernel.evaluate(np.array([[px], [py]]), x, y)[:, 0].tolist()
        assert list(kernel.point(px, py, x, y)) == expected
