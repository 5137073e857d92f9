"""The safety model: gradients, and the casl.model/v1 file evaluated on its own."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import casl
from casl.errors import InvalidModel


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


def test_file_alone_evaluates_h(tmp_path, paper_fit):
    path = tmp_path / "model.json"
    paper_fit.model.save(path)
    doc = json.loads(path.read_text())
    assert (
        doc["format"] == "casl.model/v1" and doc["kernel"] == "rbf" and doc["input"] == "position"
    )
    p = np.array([0.3, 0.7])
    by_hand = doc["bias"] + sum(
        t * math.exp(-((p[0] - c[0]) ** 2 + (p[1] - c[1]) ** 2) / (2 * doc["sigma"] ** 2))
        for t, c in zip(doc["theta"], doc["centers"], strict=True)
    )
    assert by_hand == pytest.approx(paper_fit.model.h(p[None])[0], abs=1e-12)
    assert doc["fit"]["status"] == paper_fit.status
    assert set(doc["fit"]["timings"]) == {"build_s", "solve_s"}
    loaded = casl.load_model(path)
    np.testing.assert_array_equal(loaded.theta, paper_fit.model.theta)


def test_unicycle_model_says_it_reads_the_lookahead_point():
    model = casl.SafetyModel(
        sigma=0.3,
        centers=[[0, 0]],
        theta=[1.0],
        bias=0.0,
        dynamics="unicycle",
        dynamics_params={"lookahead": 0.4},
    )
    doc = model.to_json_dict()
    assert doc["input"] == "lookahead" and doc["lookahead"] == 0.4
    again = casl.SafetyModel.from_json_dict(doc)
    assert again.dynamics_model().lookahead == 0.4
    state = np.array([[-0.4, 0.0, 0.0]])  # look-ahead point at the centre
    assert model.h_states(state)[0] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"format": "casl.dataset/v1"}, "casl.model/v1"),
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
            "malformed",
        ),
    ],
)
def test_bad_model_files_are_refused(tmp_path, doc, message):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InvalidModel, match=message):
        casl.load_model(path)
