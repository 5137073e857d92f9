"""``casl fit`` and ``casl paper``: files in, files out, one-line errors."""

from __future__ import annotations

import json

import pytest

import casl
from casl.cli import main


def test_paper_writes_dataset_model_metrics_and_figure(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path)]) == 0
    assert {p.name for p in tmp_path.iterdir()} >= {
        "dataset.json",
        "model.json",
        "metrics.json",
        "figure.png",
    }
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["contacts_blamed"] == 1.0 and metrics["iou"] >= 0.5
    assert (tmp_path / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    casl.load_model(tmp_path / "model.json")
    assert "IoU" in capsys.readouterr().out


def test_fit_reads_a_dataset_and_writes_a_model(tmp_path, paper_data, capsys):
    data, model = tmp_path / "d.json", tmp_path / "m.json"
    paper_data.save(data)
    assert main(["fit", str(data), "-o", str(model), "--sigma", "0.08", "--C", "2"]) == 0
    loaded = casl.load_model(model)
    assert loaded.sigma == 0.08
    assert loaded.info["fit"]["config"]["C"] == 2.0
    assert "optimal" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["fit", "{missing}", "-o", "{out}"], "cannot read dataset"),
        (["fit", "{bad}", "-o", "{out}"], "field 'reward'"),
        (["fit", "{good}", "-o", "{out}", "--C", "-1"], "--C"),
        (["fit", "{good}", "-o", "{out}", "--alpha", "0"], "--alpha"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, paper_data, capsys, args, message):
    good = tmp_path / "good.json"
    paper_data.save(good)
    bad = tmp_path / "bad.json"
    doc = paper_data.to_json_dict()
    doc["demonstrations"][0]["reward"] = -3.0  # a success with a negative reward
    bad.write_text(json.dumps(doc))
    paths = {
        "missing": tmp_path / "nope.json",
        "out": tmp_path / "m.json",
        "bad": bad,
        "good": good,
    }
    assert main([a.format(**paths) for a in args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1


def _scripted_file(tmp_path, world="paper", runs=4):
    path = tmp_path / f"{world}.json"
    casl.scripted_dataset(casl.World.load(world), n_runs=runs, seed=0).save(path)
    return path


def test_fit_says_which_settings_it_used_and_takes_the_worlds(tmp_path, capsys):
    data, model = _scripted_file(tmp_path), tmp_path / "m.json"
    assert main(["fit", str(data), "-o", str(model)]) == 0
    settings = capsys.readouterr().out.splitlines()[0]
    assert settings.startswith("settings: ") and "sigma=0.3 (world paper)" in settings
    assert casl.load_model(model).info["fit"]["config"] == casl.fit_config_for(
        casl.load_dataset(data)
    ).config.model_dump(mode="json")
    unnamed = json.loads(data.read_text())
    del unnamed["world"]  # a dataset naming no world takes --world's settings
    data.write_text(json.dumps(unnamed))
    assert main(["fit", str(data), "-o", str(model), "--sigma", "0.4", "--world", "doorway"]) == 0
    settings = capsys.readouterr().out.splitlines()[0]
    assert "sigma=0.4 (option)" in settings and "(world doorway)" in settings


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--C", "inf"], "--C: Input should be a finite number"),
        (["--center-spacing", "0.1"], "--center-spacing"),
        (["--world", "nosuchworld"], "nosuchworld"),
    ],
)
def test_bad_fit_settings_are_named_in_one_line(tmp_path, capsys, args, message):
    data = _scripted_file(tmp_path, runs=2)
    assert main(["fit", str(data), "-o", str(tmp_path / "m.json"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "m.json").exists()


def test_a_dataset_with_an_unknown_dynamics_parameter_is_one_line(tmp_path, capsys):
    data = _scripted_file(tmp_path, runs=2)
    doc = json.loads(data.read_text())
    doc["dynamics_params"]["wheel_base"] = 0.6
    data.write_text(json.dumps(doc))
    assert main(["fit", str(data), "-o", str(tmp_path / "m.json")]) == 2
    err = capsys.readouterr().err
    assert (
        "wheel_base" in err
        and "lookahead" in err
        and err.count("\n") == 1
        and "Traceback" not in err
    )


# `casl --help` and a usage error must answer at once: the command line's own modules import no
# numerical or storage library. Run with `casl` as a bare namespace (its __init__ not run), so
# this holds for casl.cli whatever the package's own __init__ imports.
_CLI_ONLY = """
import sys, types
package = types.ModuleType("casl")
package.__path__ = [sys.argv[1]]
sys.modules["casl"] = package
import casl.cli
try:
    casl.cli.main(sys.argv[2:])
except SystemExit:
    pass
heavy = {"numpy", "scipy", "pydantic", "cvxpy", "matplotlib", "sqlite_utils", "viser", "clarabel"}
print(sorted({m.split(".")[0] for m in sys.modules} & heavy))
"""


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["fit", "--help"],
        ["fit", "d.json", "--sigma", "x"],
        ["evaluate", "--help"],
        ["verify", "m.json"],
        ["simulate", "paper", "--runs", "0", "-o", "d.json"],
        ["profiles", "list", "--help"],
        ["suggest", "--help"],
        ["paper", "--help"],
        ["serve", "--port", "99999"],
    ],
)
def test_help_and_usage_errors_import_no_heavy_library(argv, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    package = Path(casl.__file__).parent
    done = subprocess.run(
        [sys.executable, "-c", _CLI_ONLY, str(package), *argv],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(package.parent), "PATH": "/usr/bin:/bin"},
        timeout=60,
        check=False,
    )
    assert done.stdout.splitlines()[-1] == "[]", (done.stdout, done.stderr)


def test_the_help_texts_defaults_are_the_librarys():
    from casl.cli import evaluate, verify

    assert vars(evaluate._DEFAULTS) == casl.FilterConfig().model_dump(
        include=set(vars(evaluate._DEFAULTS))
    )
    assert vars(verify._DEFAULTS) == casl.VerifyConfig().model_dump(
        include=set(vars(verify._DEFAULTS))
    )


def test_counts_of_one_are_singular(tmp_path, capsys):
    out = tmp_path / "one.json"
    assert main(["simulate", "paper", "--runs", "1", "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert said.startswith("1 run in 'paper' (") and "1 runs" not in said
    assert "1 successes" not in said and "1 failures" not in said
