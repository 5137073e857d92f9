"""casl.simulation.examples: the shipped example runs are the scripted drivers' own, read not
simulated; anything else is simulated."""

from __future__ import annotations

import gzip
import json

import pytest

from casl.data.world import World, list_worlds
from casl.simulation import examples
from casl.simulation.drivers import scripted_dataset
from casl.simulation.examples import EXAMPLE_RUNS, example_dataset, write_examples
from casl.simulation.sim import WheelchairConfig

REGENERATE = "the shipped example runs are stale: run python -m casl.simulation.examples"


@pytest.mark.parametrize("name", list_worlds())
def test_shipped_example_runs_are_what_the_drivers_drive_today(name):
    world = World.load(name)
    shipped = examples._shipped(world, WheelchairConfig())
    assert shipped is not None, REGENERATE
    fresh = scripted_dataset(world, n_runs=EXAMPLE_RUNS, seed=0, config=WheelchairConfig())
    assert shipped.model_dump() == fresh.model_dump(), REGENERATE


def test_example_dataset_reads_the_shipped_runs_without_simulating(monkeypatch):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated although shipped")

    monkeypatch.setattr(examples, "scripted_dataset", no_simulation)
    dataset = example_dataset(World.load("cluttered"))
    assert len(dataset.demonstrations) == EXAMPLE_RUNS
    assert {d.label for d in dataset.demonstrations} >= {"safe", "failure"}


def test_another_chair_count_or_edited_world_is_simulated(monkeypatch):
    asked = []
    monkeypatch.setattr(examples, "scripted_dataset", lambda *a, **k: asked.append(k) or "sim")
    world = World.load("paper")
    assert example_dataset(world, WheelchairConfig(radius=0.25)) == "sim"
    assert example_dataset(world, n_runs=4) == "sim"
    moved = world.model_copy(update={"bounds": tuple(b + 0.5 for b in world.bounds)})
    assert example_dataset(moved) == "sim"
    assert [k["n_runs"] for k in asked] == [EXAMPLE_RUNS, 4, EXAMPLE_RUNS]


def test_written_files_name_their_world_and_chair(tmp_path):
    (path, *_) = sorted(write_examples(tmp_path))
    data = json.loads(gzip.decompress(path.read_bytes()))
    world = World.load(path.name.removesuffix(".json.gz"))
    assert data["format"] == examples.FORMAT
    assert data["digest"] == examples.digest(world, WheelchairConfig())
