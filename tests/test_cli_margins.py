"""``casl fit A.json B.json --space margins``: one profile's runs in several worlds as one
margins model, which ``casl evaluate`` and ``casl verify`` read in any world."""

from __future__ import annotations

import json

import pytest

import casl
from casl.cli import main


@pytest.fixture(scope="module")
def two_worlds(tmp_path_factory):
    folder = tmp_path_factory.mktemp("margins")
    paths = []
    for name, seed in (("paper", 0), ("doorway", 1)):
        path = folder / f"{name}.json"
        casl.scripted_dataset(casl.World.load(name), n_runs=4, seed=seed).save(path)
        paths.append(str(path))
    return folder, paths


def test_fit_of_two_worlds_writes_one_v3_model_naming_both(two_worlds, capsys):
    folder, paths = two_worlds
    out = folder / "m.json"
    assert main(["fit", *paths, "-o", str(out), "--space", "margins"]) == 0
    printed = capsys.readouterr().out
    assert "space=margins (option)" in printed and "dynamics_on=none (margins default)" in printed
    assert "from your runs in doorway and paper" in printed
    doc = json.loads(out.read_text())
    assert doc["format"] == "casl.model/v3" and doc["worlds"] == ["doorway", "paper"]
    assert {f["world"] for f in doc["evidence"]["failures"]} == {"doorway", "paper"}


def test_files_of_several_worlds_are_fitted_as_margins_unless_a_floor_is_forced(two_worlds, capsys):
    folder, paths = two_worlds
    assert main(["fit", *paths, "-o", str(folder / "auto.json")]) == 0
    assert "space=margins (runs in several worlds)" in capsys.readouterr().out
    assert json.loads((folder / "auto.json").read_text())["format"] == "casl.model/v3"
    assert main(["fit", *paths, "-o", str(folder / "x.json"), "--space", "floor"]) == 2
    assert "drop --space floor" in capsys.readouterr().err
    assert not (folder / "x.json").exists()


def test_evaluate_reads_a_margins_model_in_a_world_it_never_saw(two_worlds, capsys):
    folder, paths = two_worlds
    out = folder / "m2.json"
    assert main(["fit", *paths, "-o", str(out), "--space", "margins"]) == 0
    capsys.readouterr()
    args = ["evaluate", str(out), "--world", "cluttered", "--episodes", "2", "--json"]
    assert main([*args, "--repeat-episodes", "0", "--time-limit", "20"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["world"] == "cluttered"
    assert report["filtered"]["collision_rate"] == 0.0 and report["shown_contacts"] == []


def test_fit_with_margin_residual_writes_the_residual_of_a_spot_with_nothing_near(tmp_path, capsys):
    """``--margin-residual`` (off by default) reaches the fit: a failure at a spot with nothing
    near gets a residual on its world's floor, in the model file; without it there is none."""
    from test_margin_model import person_with_a_spot

    _, runs, _ = person_with_a_spot()
    runs.save(tmp_path / "runs.json")
    plain, residual = tmp_path / "plain.json", tmp_path / "residual.json"
    common = ["fit", str(tmp_path / "runs.json"), "--space", "margins"]
    assert main([*common, "-o", str(plain)]) == 0
    assert main([*common, "--margin-residual", "-o", str(residual)]) == 0
    assert "margin_residual=True (option)" in capsys.readouterr().out
    assert "residuals" not in json.loads(plain.read_text())
    doc = json.loads(residual.read_text())
    assert list(doc["residuals"]) == ["paper"]
    assert doc["residuals"]["paper"]["format"] == "casl.model/v2"
