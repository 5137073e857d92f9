"""The learner beyond the plane: the arm scenario in 3-D (the issue's credit-assignment targets,
as the paper scenario's in tests/test_learner.py) and the same runs lifted to 6-D."""

from __future__ import annotations

import numpy as np
import pytest

import casl
from casl.assessment.metrics import evaluate_fit
from casl.core.kernel import occupied_centers
from casl.simulation.scenarios import ArmScenario, arm_dataset

ARM = ArmScenario()


@pytest.fixture(scope="module")
def arm_data() -> casl.Dataset:
    return arm_dataset(seed=0)


@pytest.fixture(scope="module")
def arm_fit(arm_data) -> casl.FitResult:
    return casl.fit(arm_data)  # the defaults casl fit uses (fit_config_for)


def _metrics(result, dataset):
    return evaluate_fit(
        result, dataset, ARM.clearance, bounds=ARM.bounds, resolution=40, near_obstacle=0.01
    )


def test_the_arm_scenario_has_safe_daring_and_failed_runs(arm_data):
    labels = [d.label for d in arm_data.demonstrations]
    assert {labels.count(k) for k in ("safe", "semisafe", "failure")} == {8, 4, 6}
    assert arm_data.dynamics_model().state_dim == 3
    assert 1500 <= sum(len(d) for d in arm_data.demonstrations) <= 1900  # about 1.7k samples
    for demo in arm_data.failures:  # failed runs stop at the ball, on it, never inside
        assert abs(ARM.clearance(demo.states[-1:])[0]) < 1e-9
        assert np.all(ARM.clearance(demo.states[:-1]) > 0)


def test_arm_every_contact_is_blamed_and_successful_samples_stay_safe(arm_fit, arm_data):
    m = _metrics(arm_fit, arm_data)
    assert arm_fit.status == "optimal" and arm_fit.contacts_missed == ()
    assert m["contacts_blamed"] == 1.0
    assert m["safe_samples_safe"] >= 0.99
    assert m["semisafe_samples_safe"] >= 0.95  # the daring runs
    assert m["near_obstacle_blamed"] >= 0.9


def test_arm_failure_samples_a_safe_run_also_passed_are_exonerated(arm_fit, arm_data):
    m = _metrics(arm_fit, arm_data)
    assert m["shared_with_safe_exonerated"] >= 0.8
    credit = arm_fit.credit
    assert not np.any(credit.blamed[credit.sample == 0])  # where every failed run starts


def test_arm_ball_no_run_entered_is_unsafe(arm_fit, arm_data):
    assert arm_fit.model.h([ARM.obstacle_center])[0] < 0
    assert _metrics(arm_fit, arm_data)["obstacle_covered"] >= 0.8


def test_beyond_the_plane_centres_lie_only_in_occupied_cells(arm_fit, arm_data):
    program = arm_fit.program
    points = np.vstack([program.lower.points, program.failures.points])
    main = program.widths == program.sigma
    cells = occupied_centers(
        np.vstack(
            [
                np.concatenate([d.states for d in arm_data.demonstrations]),
                program.contact_points,
            ]
        ),
        program.sigma,
    )
    assert main.sum() == len(cells) < len(points)
    np.testing.assert_allclose(np.sort(program.centers[main], axis=0), np.sort(cells, axis=0))


@pytest.mark.parametrize("d", [4, 6])
def test_the_same_reach_in_more_dimensions_still_blames_every_contact(d):
    data = arm_dataset(seed=0, dim=d)
    result = casl.fit(data)
    assert result.model.dim == d and result.status in ("optimal", "optimal_inaccurate")
    assert result.contacts_missed == ()
    successes = np.concatenate([s.states for s in data.successes])
    assert np.mean(result.model.h_states(successes) >= 0) >= 0.99
    wrist = data.failures[0].states[-1, 3:]  # the ball, where the wrist was at a contact
    assert result.model.h([[*ARM.obstacle_center, *wrist]])[0] < 0


@pytest.mark.parametrize("seed", [1, 2, 3, 7])
def test_the_arm_targets_hold_on_other_seeds(seed):
    data = arm_dataset(seed=seed)
    m = _metrics(casl.fit(data), data)
    assert m["contacts_blamed"] == 1.0
    assert m["safe_samples_safe"] >= 0.99 and m["semisafe_samples_safe"] >= 0.95
    assert m["shared_with_safe_exonerated"] >= 0.8
