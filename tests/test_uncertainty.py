"""casl.uncertainty: each measure on points and states, its defining formula, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import casl
from casl.active.uncertainty import MEASURES, uncertainty_of
from casl.learner.rows import collect


@pytest.fixture(scope="module")
def world() -> casl.World:
    return casl.World.load("paper")


@pytest.fixture(scope="module")
def runs(world):
    return casl.scripted_dataset(world, n_runs=6, seed=3)


@pytest.fixture(scope="module")
def result(runs, world) -> casl.FitResult:
    return casl.fit(runs, casl.fit_config_for(runs, world).config)


def on_a_run(runs: casl.Dataset) -> np.ndarray:
    """The middle of the first successful run (the chair's centre)."""
    d = runs.successes[0]
    return d.states[len(d) // 2, :2]


def along_a_run(runs: casl.Dataset) -> np.ndarray:
    """Nine points along the first successful run (the chair's centre)."""
    d = runs.successes[0]
    return d.states[:: len(d) // 8, :2]


FAR = [[7.6, 0.4]]  # a floor corner no scripted route goes near


@pytest.fixture(scope="module")
def measures(runs, result):
    """Every measure but the bootstrap (its refits are tested once, below), built once."""
    return {m: uncertainty_of(result, runs, measure=m) for m in MEASURES if m != "bootstrap"}


@pytest.mark.parametrize("measure", [m for m in MEASURES if m != "bootstrap"])
def test_every_measure_is_finite_on_points_and_states_with_one_value_each(runs, measures, measure):
    points = np.array([on_a_run(runs), *FAR, [4.0, 6.0]])
    u = measures[measure].points(points)
    assert u.shape == (3,) and np.all(np.isfinite(u)) and np.all(u >= 0)
    if measure != "coverage":
        assert np.all(u <= 1)
    states = runs.successes[0].states[::20]
    assert measures[measure].states(states).shape == (len(states),)


@pytest.mark.parametrize("measure", ["laplace", "posterior", "density"])
def test_kernel_and_density_measures_are_one_far_from_every_run_and_low_on_one(
    runs, measures, measure
):
    u = measures[measure]
    assert u.points(FAR)[0] > 0.99
    # Along the run, not at one point of it: the Laplace measure counts only the rows that are
    # active, and where the frontier holds h down, a run's own rows can go slack in places.
    assert np.median(u.points(along_a_run(runs))) < 0.5


def test_a_state_is_as_uncertain_as_its_most_uncertain_rim_point(runs, result):
    u = uncertainty_of(result, runs, measure="density")
    state = np.array([[7.0, 1.0, 0.3]])
    rim = result.model.barrier_points(state)[0, result.model.points.learned]
    assert u.states(state)[0] == pytest.approx(u.points(rim).max())


def test_coverage_is_the_two_valued_bootstraps_spread_of_the_runs_within_sigma(runs, result):
    """u = |h - b| sqrt(q (1 - q)), q = exp(-k), k the runs that came within sigma (counted here
    by brute force, at points where the count does not depend on the grid's rounding)."""
    model = result.model
    u = uncertainty_of(result, runs, measure="coverage")
    s = collect(runs, result.program.barrier, ("safe", "semisafe", "failure"))
    trees = [cKDTree(s.points[s.run == r]) for r in np.unique(s.run)]
    rng = np.random.default_rng(0)
    probe = np.vstack(
        [rng.uniform([0, 0], [8, 8], (400, 2)), s.points[rng.integers(len(s.points), size=400)]]
    )
    sigma = model.sigma

    def count(radius):
        return np.sum([t.query(probe)[0] <= radius for t in trees], axis=0)

    k_in, k_out = count(0.6 * sigma), count(1.5 * sigma)
    stable = k_in == k_out
    assert stable.sum() > 200 and (k_out[stable] > 0).sum() > 50 and (k_out[stable] == 0).sum() > 50
    q = np.exp(-k_out[stable])
    expected = np.abs(model.h(probe[stable]) - model.bias) * np.sqrt(q * (1 - q))
    np.testing.assert_allclose(u.points(probe[stable]), expected, atol=1e-9)
    np.testing.assert_array_equal(u.covering(probe[stable]), k_out[stable])


def test_only_the_coverage_measure_counts_runs(runs, measures):
    with pytest.raises(casl.InvalidConfig, match="does not count runs"):
        measures["density"].covering(FAR)


def test_the_bootstrap_is_the_spread_of_refits_and_deterministic_for_a_seed(runs, result):
    points = np.array([*FAR, on_a_run(runs), [4.0, 2.2]])
    a = casl.uncertainty(result, points, dataset=runs, measure="bootstrap", samples=2, seed=1)
    b = casl.uncertainty(result, points, dataset=runs, measure="bootstrap", samples=2, seed=1)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.isfinite(a)) and np.all(a >= 0)
    assert a[0] < 0.01  # nobody drove there: every refit says about the bias
    states = runs.successes[0].states[::40]
    u = casl.uncertainty(result, states=states, dataset=runs, measure="bootstrap", samples=2)
    assert u.shape == (len(states),)


def test_a_stored_model_with_its_dataset_gives_the_same_as_its_fit(runs, result, tmp_path):
    result.model.save(tmp_path / "m.json")
    stored = casl.load_model(tmp_path / "m.json")
    points = np.array([on_a_run(runs), *FAR, [3.0, 3.0]])
    for measure in ("laplace", "coverage"):
        np.testing.assert_allclose(
            casl.uncertainty(stored, points, dataset=runs, measure=measure),
            casl.uncertainty(result, points, dataset=runs, measure=measure),
            atol=1e-6,
        )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"points": FAR, "measure": "entropy"}, "unknown uncertainty measure"),
        ({}, "either points or states"),
        ({"points": FAR, "measure": "coverage"}, "needs the dataset"),
        ({"points": FAR, "measure": "bootstrap"}, "needs the dataset"),
    ],
)
def test_bad_arguments_are_one_clear_invalid_config(result, kwargs, message):
    with pytest.raises(casl.InvalidConfig, match=message):
        casl.uncertainty(result, **kwargs)
