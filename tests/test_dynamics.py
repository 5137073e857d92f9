"""One contract check run over every dynamics model (as Gymnasium's check_env does)."""

from __future__ import annotations

import numpy as np
import pytest

from casl.dynamics import DYNAMICS, SingleIntegrator, Unicycle, make_dynamics

MODELS = [make_dynamics(name) for name in sorted(DYNAMICS)]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_shapes_and_vectorisation(model, rng):
    n, m = model.state_dim, model.control_dim
    x = rng.normal(size=(5, n))
    u = rng.normal(size=(5, m))
    assert model.f(x).shape == (5, n)
    assert model.g(x).shape == (5, n, m)
    assert model.barrier_point(x).shape == (5, 2)
    a, b = model.barrier_rates(x)
    assert a.shape == (5, 2) and b.shape == (5, 2, m)
    stacked = model.xdot(x, u)
    for i in range(5):
        np.testing.assert_allclose(model.xdot(x[i], u[i]), stacked[i])


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_barrier_rates_match_finite_difference_of_barrier_point(model, rng):
    x = rng.normal(size=model.state_dim)
    u = rng.normal(size=model.control_dim)
    eps = 1e-6
    numeric = (model.barrier_point(x + eps * model.xdot(x, u)) - model.barrier_point(x)) / eps
    np.testing.assert_allclose(model.barrier_velocity(x, u), numeric, atol=1e-5)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_step_follows_xdot_for_small_dt(model, rng):
    x = rng.normal(size=model.state_dim)
    u = rng.normal(size=model.control_dim)
    dt = 1e-6
    np.testing.assert_allclose((model.step(x, u, dt) - x) / dt, model.xdot(x, u), atol=1e-4)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_clip_respects_bounds(model, rng):
    u = model.clip(rng.normal(scale=10, size=(20, model.control_dim)))
    assert np.all(u >= model.u_min) and np.all(u <= model.u_max)


def test_unicycle_lookahead_lets_both_inputs_move_the_barrier_point():
    _, b = Unicycle(lookahead=0.3).barrier_rates(np.array([0.0, 0.0, 0.7]))
    assert abs(np.linalg.det(b)) == pytest.approx(0.3)


def test_unicycle_exact_step_drives_a_circle():
    chair = Unicycle()
    x = np.array([0.0, 0.0, 0.0])
    for _ in range(100):  # a full turn at omega = pi / 5 over 10 s
        x = chair.step(x, [1.0, np.pi / 5], 0.1)
    np.testing.assert_allclose(x[:2], [0.0, 0.0], atol=1e-9)


def test_unknown_dynamics_name_is_refused():
    with pytest.raises(ValueError, match="unknown dynamics 'bicycle'"):
        make_dynamics("bicycle")


def test_bounds_must_be_ordered():
    with pytest.raises(ValueError, match="u_min"):
        SingleIntegrator(u_min=(1, 1), u_max=(0, 0))
