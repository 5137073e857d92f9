"""A second robot added the documented way (docs/dynamics.md): the 3-D double integrator of the
docs' example, run from the docs' own code, through the dynamics contract, a fit, its model file
and the filter."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import casl
from casl.core.dynamics import DYNAMICS
from casl.simulation.scenarios import ArmScenario, arm_dataset

DOC = Path(__file__).resolve().parents[1] / "docs" / "dynamics.md"


@pytest.fixture(scope="module")
def robot():
    """The class the docs define, registered for this module's tests and removed after."""
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    namespace: dict = {}
    exec(compile(code, str(DOC), "exec"), namespace)
    yield namespace["DoubleIntegrator3"]
    DYNAMICS.pop("double_integrator_3d")


@pytest.fixture(scope="module")
def reaches(robot) -> casl.Dataset:
    """The arm scenario's reaches as the double integrator's states (position, velocity), no
    controls (finite differences of the states give the accelerations)."""
    arm = arm_dataset(seed=0)
    demos = []
    for d in arm.demonstrations:
        velocity = np.vstack([np.diff(d.states, axis=0) / arm.dt, np.zeros((1, 3))])
        demos.append(
            {
                "id": d.id,
                "label": d.label,
                "reward": d.reward,
                "states": np.hstack([d.states, velocity]),
            }
        )
    return casl.Dataset(dynamics="double_integrator_3d", dt=arm.dt, demonstrations=demos)


def test_the_robot_meets_the_dynamics_contract(robot, rng):
    model = casl.make_dynamics("double_integrator_3d", tau=0.2)
    x, u = rng.normal(size=(5, 6)), rng.normal(size=(5, 3))
    assert model.barrier_point(x).shape == (5, 3)
    eps = 1e-6
    numeric = (model.barrier_point(x + eps * model.xdot(x, u)) - model.barrier_point(x)) / eps
    np.testing.assert_allclose(model.barrier_velocity(x, u), numeric, atol=1e-5)
    _, b = model.barrier_rates(x)
    np.testing.assert_allclose(b[0], 0.2 * np.eye(3))  # the input moves the look-ahead point
    with pytest.raises(casl.CaslError, match="no parameter 'mass'"):
        casl.make_dynamics("double_integrator_3d", mass=2.0)


def test_runs_of_the_new_robot_fit_and_the_model_file_names_it(reaches, tmp_path):
    assert reaches.demonstrations[0].controls.shape[1] == 3  # from finite differences
    result = casl.fit(reaches)
    assert result.model.dim == 3 and result.contacts_missed == ()
    points = np.concatenate(
        [result.model.barrier_points(d.states)[:, 0] for d in reaches.successes]
    )
    assert np.mean(result.model.h(points) >= 0) >= 0.99
    assert result.model.h([ArmScenario().obstacle_center])[0] < 0
    result.model.save(tmp_path / "m.json")
    back = casl.load_model(tmp_path / "m.json")
    assert back.dynamics == "double_integrator_3d" and back.dynamics_model().tau == 0.3


def test_the_filter_keeps_the_new_robot_out_of_what_it_learned(reaches):
    model = casl.fit(reaches).model
    f = casl.SafetyFilter(model)
    centre = np.array(ArmScenario().obstacle_center)
    x = np.concatenate([centre + [0.0, -0.15, 0.0], [0.0, 0.3, 0.0]])  # heading for the ball
    result = f.filter(x, [0.0, 2.0, 0.0])
    assert result.active and result.u[1] < 2.0
    assert f.barrier_condition(x, result.u) >= -1e-9
