"""Recorded runs in: flat arrays and CSV files to datasets, with the run-splitting rules."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import casl
from casl.core.errors import CaslError, InvalidFile
from casl.data.importers import from_arrays, from_csv
from casl.simulation.scenarios import arm_dataset


@pytest.fixture(scope="module")
def arm() -> casl.Dataset:
    return arm_dataset(seed=0)


def _flat(dataset: casl.Dataset, alias: bool = True):
    names = {"failure": "unsafe", "semisafe": "daring"} if alias else {}
    states = np.concatenate([d.states for d in dataset.demonstrations])
    labels = [names.get(d.label, d.label) for d in dataset.demonstrations for _ in range(len(d))]
    run = [d.id for d in dataset.demonstrations for _ in range(len(d))]
    t = np.concatenate([np.arange(len(d)) * dataset.dt for d in dataset.demonstrations])
    return states, labels, run, t


def test_runs_come_from_the_run_column(arm):
    states, labels, run, _ = _flat(arm)
    ds = casl.Dataset.from_arrays(states, labels, run=run, dt=arm.dt)
    assert [d.id for d in ds.demonstrations] == [d.id for d in arm.demonstrations]
    assert [d.label for d in ds.demonstrations] == [d.label for d in arm.demonstrations]
    for got, want in zip(ds.demonstrations, arm.demonstrations, strict=True):
        np.testing.assert_array_equal(got.states, want.states)


@pytest.mark.parametrize("with_time", [True, False])
def test_without_a_run_column_runs_split_at_time_or_position_gaps(arm, with_time):
    states, labels, _, t = _flat(arm)
    imported = from_arrays(
        states, labels, t=t if with_time else None, dt=None if with_time else arm.dt
    )
    lengths = [len(d) for d in imported.dataset.demonstrations]
    assert lengths == [len(d) for d in arm.demonstrations]
    rule = next(n for n in imported.notes if n.startswith("runs:"))
    assert ("t steps back" in rule) == with_time and ("state jumps" in rule) != with_time
    assert imported.dataset.dt == pytest.approx(arm.dt)


def test_aliases_default_rewards_and_controls_are_said(arm):
    states, labels, run, _ = _flat(arm)
    imported = from_arrays(states, labels, run=run, dt=arm.dt)
    notes = " | ".join(imported.notes)
    assert "label 'unsafe' read as 'failure'" in notes
    assert "label 'daring' read as 'semisafe'" in notes
    assert "no rewards" in notes and "finite differences" in notes
    ds = imported.dataset
    assert {d.reward for d in ds.demonstrations} == {1.0, 0.5, -0.5}
    assert ds.model_extra["imported"]["notes"] == imported.notes  # kept in the file too
    np.testing.assert_allclose(
        ds.demonstrations[0].controls[:-1], arm.demonstrations[0].controls[:-1]
    )


def test_imported_arm_runs_fit_with_every_contact_blamed(arm):
    states, labels, _, t = _flat(arm)
    result = casl.fit(casl.Dataset.from_arrays(states, labels, t=t))
    assert result.model.dim == 3 and result.contacts_missed == ()


def test_a_csv_file_reads_as_the_same_runs(arm, tmp_path):
    path = tmp_path / "arm.csv"
    states, labels, run, t = _flat(arm)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["run", "t", "x", "y", "z", "label", "reward"])
        rewards = [d.reward for d in arm.demonstrations for _ in range(len(d))]
        for row in zip(run, t, *states.T, labels, rewards, strict=True):
            writer.writerow([repr(float(v)) if not isinstance(v, str) else v for v in row])
    imported = from_csv(path)
    assert imported.notes[0] == "states: columns x, y, z"
    ds = imported.dataset
    assert [(d.id, d.label, d.reward) for d in ds.demonstrations] == [
        (d.id, d.label, d.reward) for d in arm.demonstrations
    ]
    np.testing.assert_array_equal(ds.demonstrations[3].states, arm.demonstrations[3].states)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x,y\n0,0\n1,1\n", "no 'label' column"),
        ("x,y,label\n0,0,safe\n1,oops,safe\n", "line 3, column 'y': not a number"),
        ("x,y,label\n0,0,safe\n1\n", "line 3: 1 values for 3 columns"),
        (
            "run,x,y,label\na,0,0,safe\na,1,0,safe\nb,0,1,safe\nb,1,1,safe\na,2,0,safe\n",
            "comes back",
        ),
        ("run,t,x,y,label\na,0,0,0,safe\na,1,1,0,unsafe\n", "a run has one label"),
        ("x,y,label\n0,0,safe\n1,0,safe\n", "give dt"),
    ],
)
def test_bad_csv_files_are_casl_errors_naming_the_place(tmp_path, text, message):
    path = tmp_path / "runs.csv"
    path.write_text(text)
    with pytest.raises(CaslError, match=message):
        from_csv(path)


def test_mismatched_arrays_are_refused():
    with pytest.raises(InvalidFile, match="3 labels for 4 samples"):
        from_arrays(np.zeros((4, 2)), ["safe"] * 3, dt=0.1)


def test_a_robot_at_rest_for_a_while_is_one_run_not_many():
    rest = np.zeros((30, 3))
    moving = np.linspace(0.0, 0.3, 30)[:, None] * np.ones(3)
    elsewhere = moving + 2.0  # the next run starts far from where this one ended
    states = np.vstack([rest, moving, elsewhere])
    imported = from_arrays(states, ["safe"] * len(states), dt=0.1)
    assert [len(d) for d in imported.dataset.demonstrations] == [60, 30]
