"""``casl dataset from-csv``: a CSV file of recorded runs in, what it decided said."""

from __future__ import annotations

import json

import numpy as np

from casl.cli import main


def _csv(path, rows):
    path.write_text("\n".join(",".join(str(v) for v in r) for r in rows) + "\n")


def test_from_csv_writes_a_dataset_and_says_what_it_decided(tmp_path, capsys):
    rows = [["t", "x", "y", "z", "label"]]
    for k, label in enumerate(["safe", "daring", "unsafe"]):
        for i in range(5):
            rows.append([0.1 * i, 0.1 * i, 0.2 * k, 0.05 * i * k, label])
    src, out = tmp_path / "runs.csv", tmp_path / "d.json"
    _csv(src, rows)
    assert main(["dataset", "from-csv", str(src), "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "note: label 'unsafe' read as 'failure'" in said
    assert "note: no controls: taken from finite differences of the states" in said
    assert "3 runs (1 safe, 1 semisafe, 1 failure), 3-D single_integrator" in said
    doc = json.loads(out.read_text())
    assert [d["label"] for d in doc["demonstrations"]] == ["safe", "semisafe", "failure"]
    np.testing.assert_allclose(doc["demonstrations"][0]["controls"][0], [1.0, 0.0, 0.0])
    assert doc["dt"] == 0.1


def test_a_refused_csv_writes_nothing(tmp_path, capsys):
    src, out = tmp_path / "runs.csv", tmp_path / "d.json"
    _csv(src, [["x", "y", "label"], [0, 0, "safe"], [1, 0, "safe"]])
    assert main(["dataset", "from-csv", str(src), "-o", str(out)]) == 2
    assert "give dt" in capsys.readouterr().err
    assert not out.exists()


def test_fit_says_which_labels_it_read_as_what_and_where_controls_came_from(tmp_path, capsys):
    t = np.linspace(0.0, 1.0, 11)
    runs = [
        {"id": "a", "label": "safe", "reward": 1.0, "states": np.column_stack([t, 0 * t])},
        {"id": "b", "label": "daring", "reward": 0.2, "states": np.column_stack([t, 0 * t + 0.3])},
        {"id": "c", "label": "unsafe", "reward": -0.5, "states": np.column_stack([t, 0 * t + 0.6])},
    ]
    doc = {"format": "casl.dataset/v1", "dt": 0.1, "demonstrations": runs}
    src, out = tmp_path / "d.json", tmp_path / "m.json"
    src.write_text(json.dumps(doc, default=lambda a: a.tolist()))
    assert main(["fit", str(src), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "1 run(s) labelled 'unsafe' read as 'failure'" in err
    assert "1 run(s) labelled 'daring' read as 'semisafe'" in err
    assert "3 run(s) without controls: taken from finite differences of the states" in err
