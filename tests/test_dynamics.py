"""One contract check run over every dynamics model (as Gymnasium's check_env does)."""

from __future__ import annotations

import numpy as np
import pytest

from casl.core.dynamics import (
    DYNAMICS,
    ControlAffine,
    SingleIntegrator,
    SingleIntegratorParams,
    Unicycle,
    make_dynamics,
)
from casl.core.errors import CaslError

MODELS = [make_dynamics(name) for name in sorted(DYNAMICS)] + [
    make_dynamics("single_integrator", state_dim=n) for n in (3, 6)
]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.name)
def test_shapes_and_vectorisation(model, rng):
    n, m = model.state_dim, model.control_dim
    x = rng.normal(size=(5, n))
    u = rng.normal(size=(5, m))
    assert model.f(x).shape == (5, n)
    assert model.g(x).shape == (5, n, m)
    d = model.point_dim
    assert model.barrier_point(x).shape == (5, d)
    a, b = model.barrier_rates(x)
    assert a.shape == (5, d) and b.shape == (5, d, m)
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


@pytest.mark.parametrize("n", [2, 3, 4, 6, 8])
def test_single_integrator_takes_its_dimension_from_the_states(n):
    model = make_dynamics("single_integrator", state_dim=n)
    assert (model.state_dim, model.control_dim, model.point_dim) == (n, n, n)
    assert model.u_min.tolist() == [-1.0] * n and model.u_max.tolist() == [1.0] * n
    x = np.arange(n, dtype=float)
    np.testing.assert_array_equal(model.barrier_point(x), x)  # h is read at x itself, all of it


def test_three_dimensional_bounds_make_a_three_dimensional_integrator():
    model = SingleIntegrator(u_min=(-1, -1, -1), u_max=(1, 1, 1))
    assert model.state_dim == 3 and model.state_names == ("x", "y", "z")
    np.testing.assert_allclose(model.xdot(np.zeros(3), [0.5, -0.5, 1.0]), [0.5, -0.5, 1.0])


@pytest.mark.parametrize(
    ("u_min", "u_max", "message"),
    [
        ((-1, -1, -1), (1, 1), "u_max must have 3 entries"),
        ((-1,), (1,), "2 to 8 axes"),
        ((-1, float("nan")), (1, 1), "finite"),
        (("a", "b"), (1, 1), "u_min must be 2 numbers"),
    ],
)
def test_bad_bounds_are_a_casl_error(u_min, u_max, message):
    with pytest.raises(CaslError, match=message):
        SingleIntegrator(u_min=u_min, u_max=u_max)


def test_a_dynamics_without_a_barrier_point_refuses_rather_than_cut_its_state():
    class Pendulum(ControlAffine):
        name = "pendulum"
        state_dim, control_dim = 2, 1
        Params = SingleIntegratorParams

        def f(self, x):
            x = np.asarray(x, dtype=float)
            return np.stack([x[..., 1], -np.sin(x[..., 0])], axis=-1)

        def g(self, x):
            x = np.asarray(x, dtype=float)
            return np.broadcast_to([[0.0], [1.0]], (*x.shape[:-1], 2, 1))

    with pytest.raises(CaslError, match="declares no barrier point"):
        Pendulum(u_min=(-1,), u_max=(1,)).body_points(np.zeros(2), np.zeros((1, 2)))


def test_controls_from_states_invert_the_dynamics(rng):
    chair = Unicycle()
    x = np.zeros(3)
    u = np.column_stack([rng.uniform(0.2, 1.0, 30), rng.uniform(-1, 1, 30)])
    states = [x]
    for ui in u[:-1]:
        states.append(chair.step(states[-1], ui, 0.05))
    recovered = chair.controls_from_states(np.array(states), 0.05)
    # forward differences of an arc: the speed within a fraction of a percent, the turn exactly
    np.testing.assert_allclose(recovered[:-1, 1], u[:-1, 1], atol=1e-9)
    np.testing.assert_allclose(recovered[:-1, 0], u[:-1, 0], rtol=2e-3)
