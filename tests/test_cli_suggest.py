"""``casl suggest``: the text and the ``casl.suggestions/v1`` JSON, and one-line refusals."""

from __future__ import annotations

import json

import pytest

import casl
from casl.cli import main


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("suggest") / "runs.json"
    casl.scripted_dataset(casl.World.load("doorway"), n_runs=6, seed=2).save(path)
    return path


def test_suggest_prints_k_suggestions_with_what_to_do_and_why(dataset_file, capsys):
    assert main(["suggest", str(dataset_file), "--world", "doorway", "-k", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "2 suggestions for 6 runs in 'doorway':"
    kinds = [line.split(" ")[0] for line in out[1:] if not line.startswith("    ")]
    assert len(kinds) == 2 and "drive" in kinds
    assert any(line.startswith("drive [") and "heading" in line for line in out)


def test_suggest_json_is_the_documented_format_and_the_librarys_result(dataset_file, capsys):
    assert main(["suggest", str(dataset_file), "--world", "doorway", "--seed", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "casl.suggestions/v1"
    assert (doc["world"], doc["seed"], doc["k"], doc["runs"]) == ("doorway", 3, 3, 6)
    expected = casl.suggest(
        casl.load_dataset(dataset_file), casl.World.load("doorway"), k=3, seed=3
    )
    assert [casl.Suggestion.model_validate(s) for s in doc["suggestions"]] == expected
    drive = next(s for s in doc["suggestions"] if s["kind"] == "drive")
    assert set(drive["start"]) == {"x", "y", "heading"} and set(drive["target"]) == {
        "center",
        "radius",
    }


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--world", "paper"], "driven in world 'doorway', not 'paper'"),
        (["--world", "nowhere"], "nowhere"),
        (["--world", "doorway", "-k", "0"], "must be a whole number from 1 to 100"),
    ],
)
def test_bad_input_is_one_line_on_stderr_and_exit_2(dataset_file, capsys, argv, message):
    if "-k" in argv:  # a usage error: argparse exits
        with pytest.raises(SystemExit) as stop:
            main(["suggest", str(dataset_file), *argv])
        assert stop.value.code == 2
    else:
        assert main(["suggest", str(dataset_file), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
