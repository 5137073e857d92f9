"""The safety model: gradients, barrier points, and the casl.model/v2 file (v1 files still load)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import casl
from casl.core.barrier import BarrierPoints
from casl.core.errors import InvalidModel
from casl.core.kernel import rbf_features


def _model(seed: int, n: int = 20) -> casl.SafetyModel:
    rng = np.random.default_rng(seed)
    return casl.SafetyModel(
        sigma=0.2, centers=rng.random((n, 2)), theta=rng.normal(size=n), bias=0.1
    )


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), x=st.floats(-0.5, 1.5), y=st.floats(-0.5, 1.5))
def test_gradient_matches_finite_difference(seed, x, y):
    model = _model(seed)
    p = np.array([[x, y]])
    eps = 1e-6
    numeric = [
        (model.h(p + [[eps, 0]])[0] - model.h(p - [[eps, 0]])[0]) / (2 * eps),
        (model.h(p + [[0, eps]])[0] - model.h(p - [[0, eps]])[0]) / (2 * eps),
    ]
    np.testing.assert_allclose(model.grad(p)[0], numeric, atol=1e-6)
    h1, g1 = model.h_and_grad(p[0])
    assert h1 == pytest.approx(model.h(p)[0])
    np.testing.assert_allclose(g1, model.grad(p)[0], atol=1e-12)


def test_h_and_grad_of_many_points_are_summed_in_blocks_and_equal_the_dense_sum(monkeypatch):
    """Bounded memory: more points than one block holds give the same values as one kernel
    matrix, across the blocks' seams; none gives empty arrays."""
    import casl.core.model

    monkeypatch.setattr(casl.core.model, "BLOCK_ENTRIES", 7 * 20)  # 7 points per block
    model = _model(3)
    p = np.random.default_rng(1).uniform(-0.5, 1.5, (50, 2))
    phi = rbf_features(p, model.centers, model.sigma)
    np.testing.assert_allclose(model.h(p), phi @ model.theta + model.bias, rtol=0, atol=1e-12)
    w = phi * model.theta / model.sigma**2
    dense = w @ model.centers - w.sum(axis=1, keepdims=True) * p
    np.testing.assert_allclose(model.grad(p), dense, rtol=0, atol=1e-12)
    assert model._blocks(50)[-1] == slice(49, 50)
    assert model.h(np.zeros((0, 2))).shape == (0,) and model.grad(np.zeros((0, 2))).shape == (0, 2)


def test_file_alone_evaluates_h(tmp_path, paper_fit):
    path = tmp_path / "model.json"
    paper_fit.model.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == "casl.model/v2" and doc["kernel"] == "rbf"
    assert doc["barrier"]["kind"] == "position" and doc["barrier"]["anchors"] == [[0.0, 0.0]]
    p = np.array([0.3, 0.7])
    widths = doc.get("widths") or [doc["sigma"]] * len(doc["theta"])
    by_hand = doc["bias"] + sum(
        t * math.exp(-((p[0] - c[0]) ** 2 + (p[1] - c[1]) ** 2) / (2 * s**2))
        for t, c, s in zip(doc["theta"], doc["centers"], widths, strict=True)
    )
    assert by_hand == pytest.approx(paper_fit.model.h(p[None])[0], abs=1e-12)
    assert doc["fit"]["status"] == paper_fit.status
    assert set(doc["fit"]["timings"]) == {"build_s", "solve_s"}
    loaded = casl.load_model(path)
    np.testing.assert_array_equal(loaded.theta, paper_fit.model.theta)


V1_UNICYCLE = {  # a casl.model/v1 file as the first release wrote it
    "format": "casl.model/v1",
    "kernel": "rbf",
    "formula": "h(p) = sum_i theta_i exp(-|p - c_i|^2 / (2 sigma^2)) + bias",
    "input": "lookahead",
    "lookahead": 0.4,
    "dynamics": "unicycle",
    "dynamics_params": {"u_min": [-0.5, -1.5], "u_max": [1.2, 1.5], "lookahead": 0.4},
    "sigma": 0.3,
    "centers": [[0.0, 0.0], [1.0, 0.5]],
    "theta": [1.0, -0.5],
    "bias": 0.0,
    "fit": {"status": "optimal"},
}


def test_a_v1_unicycle_file_still_reads_the_lookahead_point():
    model = casl.SafetyModel.from_json_dict(V1_UNICYCLE)
    assert model.input == "lookahead" and model.dynamics_model().lookahead == 0.4
    assert model.info["fit"]["status"] == "optimal"
    state = np.array([[-0.4, 0.0, 0.0]])  # look-ahead point at the first centre
    assert model.h_states(state)[0] == pytest.approx(model.h([[0.0, 0.0]])[0])
    again = casl.SafetyModel.from_json_dict(model.to_json_dict())  # written back as v2
    assert again.input == "lookahead" and again.to_json_dict()["format"] == "casl.model/v2"
    np.testing.assert_array_equal(again.h_barrier(state), model.h_barrier(state))


def test_a_v1_model_filters_as_before():
    """The v1 assist: one constraint on the look-ahead point, grad h . B u + alpha h >= 0."""
    model = casl.SafetyModel.from_json_dict(V1_UNICYCLE)
    climb = casl.FilterConfig(below_level="climb")  # its row below the level as it was, too
    f = casl.SafetyFilter(model, config=climb, alpha=1.0, level=0.0, weights=(1.0, 1.0))
    x = np.array([-1.2, 0.4, 0.1])
    ell, th = 0.4, x[2]
    p = x[:2] + ell * np.array([np.cos(th), np.sin(th)])
    h, g = model.h_and_grad(p)
    b = np.array([[np.cos(th), -ell * np.sin(th)], [np.sin(th), ell * np.cos(th)]])
    for u in ([1.0, 0.0], [0.3, -1.0]):
        assert f.barrier_condition(x, u) == pytest.approx(g @ b @ u + h, abs=1e-9)


def test_a_footprint_model_reads_the_whole_rim_and_says_so():
    chair = casl.Unicycle()
    barrier = BarrierPoints.footprint(chair, 8)
    model = casl.SafetyModel(
        sigma=0.3,
        centers=[[1.0, 0.0]],
        theta=[-2.0],
        bias=1.0,
        dynamics="unicycle",
        barrier=barrier,
    )
    doc = model.to_json_dict()
    assert doc["barrier"]["kind"] == "footprint" and len(doc["barrier"]["anchors"]) == 24
    assert doc["heading"] == "rad-ccw-from-x"
    state = np.array([[0.0, 0.0, np.pi / 2]])  # the dip is beside the chair, not ahead
    rim = chair.body_points(state, np.zeros((8, 2)))[0] + barrier.rims[:8]
    assert model.h_states(state)[0] == pytest.approx(model.h(rim).min())
    again = casl.SafetyModel.from_json_dict(json.loads(json.dumps(doc)))
    np.testing.assert_allclose(again.h_barrier(state), model.h_barrier(state))


def test_a_file_of_another_heading_convention_is_refused():
    model = casl.SafetyModel(
        sigma=0.3, centers=[[0, 0]], theta=[1.0], bias=0.0, dynamics="unicycle"
    )
    doc = model.to_json_dict() | {"heading": "deg-cw-from-north"}
    with pytest.raises(InvalidModel, match="heading convention"):
        casl.SafetyModel.from_json_dict(doc)


def test_unknown_dynamics_parameters_are_refused_by_name():
    doc = dict(V1_UNICYCLE, dynamics_params={"lookahead": 0.3, "wheel_base": 0.6})
    with pytest.raises(InvalidModel, match="wheel_base"):
        casl.SafetyModel.from_json_dict(doc)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"format": "casl.dataset/v1"}, "casl.model/v2"),
        ({"format": "casl.model/v1", "kernel": "poly"}, "'kernel'"),
        (
            {
                "format": "casl.model/v1",
                "kernel": "rbf",
                "sigma": 1.0,
                "centers": [[0, 0]],
                "theta": [1],
            },
            "'bias'",
        ),
        (
            {
                "format": "casl.model/v1",
                "kernel": "rbf",
                "sigma": -1,
                "centers": [[0, 0]],
                "theta": [1],
                "bias": 0,
            },
            "sigma",
        ),
        (
            {
                "format": "casl.model/v1",
                "kernel": "rbf",
                "sigma": 1,
                "centers": [[0, 0]],
                "theta": [1, 2],
                "bias": 0,
            },
            "theta",
        ),
        (
            {
                "format": "casl.model/v1",
                "kernel": "rbf",
                "sigma": 1,
                "centers": "x",
                "theta": [1],
                "bias": 0,
            },
            "centers",
        ),
    ],
)
def test_bad_model_files_are_refused(tmp_path, doc, message):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InvalidModel, match=message):
        casl.load_model(path)


def _model_nd(seed: int, d: int, n: int = 30) -> casl.SafetyModel:
    rng = np.random.default_rng(seed)
    return casl.SafetyModel(
        sigma=0.3,
        centers=rng.random((n, d)),
        theta=rng.normal(size=n),
        bias=0.1,
        dynamics_params={"u_min": [-1.0] * d, "u_max": [1.0] * d},
    )


@pytest.mark.parametrize("d", [3, 6])
def test_n_dimensional_gradient_matches_finite_difference(d, rng):
    model = _model_nd(1, d)
    p = rng.random((4, d))
    eps = 1e-6
    numeric = np.stack(
        [(model.h(p + eps * e) - model.h(p - eps * e)) / (2 * eps) for e in np.eye(d)], axis=1
    )
    np.testing.assert_allclose(model.grad(p), numeric, atol=1e-6)
    h, g = model.h_and_grad(p[0])
    assert h == pytest.approx(model.h(p[:1])[0]) and g.shape == (d,)
    np.testing.assert_allclose(model.h_states(p), model.h(p))  # the state is the point


def test_n_dimensional_model_file_round_trips(tmp_path):
    model = _model_nd(2, 3)
    model.save(tmp_path / "m.json")
    back = casl.load_model(tmp_path / "m.json")
    assert back.dim == 3 and back.dynamics_model().state_dim == 3
    p = np.random.default_rng(0).random((5, 3))
    np.testing.assert_array_equal(back.h(p), model.h(p))


def test_points_of_another_dimension_are_refused_not_cut():
    model = _model_nd(3, 3)
    with pytest.raises(InvalidModel, match="3 coordinates"):
        model.h(np.zeros((2, 2)))
    with pytest.raises(InvalidModel, match="3 coordinates"):
        casl.SafetyModel(
            sigma=0.3,
            centers=np.zeros((4, 2)),
            theta=np.zeros(4),
            bias=0.0,
            dynamics_params={"u_min": [-1.0] * 3, "u_max": [1.0] * 3},
        )


def test_planar_tools_refuse_a_three_dimensional_model():
    model = _model_nd(4, 3)
    with pytest.raises(InvalidModel, match="verification is planar"):
        casl.verify(model, casl.World.load("paper"))
