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
