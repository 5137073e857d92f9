"""``casl import | export --world | runs`` as a user runs them, in a subprocess: datasets that name
their world, refused imports that leave the database as it was, deleting single runs."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest


def casl(*argv: str, db: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CASL_DB": str(db)}
    env.pop("CASL_PIN", None)
    return subprocess.run(
        [sys.executable, "-m", "casl", *argv],
        capture_output=True,
        text=True,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=120,
        check=False,
    )


def unicycle_dataset(prefix: str, *, world: str | None = "paper", lookahead: float = 0.3) -> dict:
    demos = []
    for i, (label, reward) in enumerate([("safe", 1.0), ("safe", 1.5), ("failure", -1.0)]):
        states = [[1.0 + 0.1 * k, 1.0 + 0.05 * i, 0.0] for k in range(6)]
        demos.append(
            {
                "id": f"{prefix}-{i}",
                "label": label,
                "reward": reward,
                "states": states,
                "controls": [[0.5, 0.0]] * 6,
            }
        )
    doc = {
        "format": "casl.dataset/v1",
        "dynamics": "unicycle",
        "dynamics_params": {"lookahead": lookahead},
        "dt": 0.1,
        "demonstrations": demos,
    }
    if world is not None:
        doc["world"] = world
    return doc


def dump(db: Path) -> list[str]:
    conn = sqlite3.connect(db)
    try:
        return list(conn.iterdump())
    finally:
        conn.close()


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "cli.db"
    assert casl("profiles", "create", "ivy", db=path).returncode == 0
    return path


def write(tmp_path: Path, name: str, doc: dict) -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_runs_imported_from_a_dataset_of_a_world_are_exported_with_that_world(
    db: Path, tmp_path: Path
):
    source = write(tmp_path, "paper-runs.json", unicycle_dataset("a"))
    assert casl("import", str(source), "--profile", "ivy", db=db).returncode == 0
    out = tmp_path / "out.json"
    done = casl("export", "--profile", "ivy", "--world", "paper", "-o", str(out), db=db)
    assert done.returncode == 0, done.stderr
    assert "wrote 3 runs" in done.stdout
    exported = json.loads(out.read_text())
    assert len(exported["demonstrations"]) == 3
    assert {d["world"] for d in exported["demonstrations"]} == {"paper"}


def test_export_of_a_world_without_runs_is_one_line_and_exit_2(db: Path, tmp_path: Path):
    source = write(tmp_path, "paper-runs.json", unicycle_dataset("a"))
    assert casl("import", str(source), "--profile", "ivy", db=db).returncode == 0
    done = casl(
        "export",
        "--profile",
        "ivy",
        "--world",
        "nosuchworld",
        "-o",
        str(tmp_path / "x.json"),
        db=db,
    )
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert "'nosuchworld'" in done.stderr and "paper" in done.stderr
    assert not (tmp_path / "x.json").exists()


def test_an_import_with_other_dynamics_than_the_world_is_refused_and_changes_nothing(
    db: Path, tmp_path: Path
):
    assert (
        casl(
            "import",
            str(write(tmp_path, "a.json", unicycle_dataset("a"))),
            "--profile",
            "ivy",
            db=db,
        ).returncode
        == 0
    )
    before = dump(db)
    other = write(tmp_path, "b.json", unicycle_dataset("b", lookahead=0.5))
    done = casl("import", str(other), "--profile", "ivy", db=db)
    assert done.returncode == 2
    line = done.stderr.strip()
    assert len(line.splitlines()) == 1 and "lookahead 0.5, not 0.3" in line
    assert "nothing was stored" in line
    assert dump(db) == before
    # the world still loads, fits and exports
    assert (
        casl(
            "export", "--profile", "ivy", "--world", "paper", "-o", str(tmp_path / "o.json"), db=db
        ).returncode
        == 0
    )
    # the same runs are welcome in another world
    elsewhere = write(tmp_path, "c.json", unicycle_dataset("c", world="doorway", lookahead=0.5))
    assert casl("import", str(elsewhere), "--profile", "ivy", db=db).returncode == 0


def test_runs_delete_removes_one_run_and_records_it_in_the_ranking_history(
    db: Path, tmp_path: Path
):
    assert (
        casl(
            "import",
            str(write(tmp_path, "a.json", unicycle_dataset("a"))),
            "--profile",
            "ivy",
            db=db,
        ).returncode
        == 0
    )
    listing = casl("runs", "list", "--profile", "ivy", db=db)
    assert listing.returncode == 0
    ids = [int(line.split()[0]) for line in listing.stdout.splitlines()[1:]]
    assert len(ids) == 3
    done = casl("runs", "delete", str(ids[1]), "--profile", "ivy", db=db)
    assert done.returncode == 0 and "a-1" in done.stdout
    again = casl("runs", "list", "--profile", "ivy", db=db)
    assert [int(line.split()[0]) for line in again.stdout.splitlines()[1:]] == [ids[0], ids[2]]
    conn = sqlite3.connect(db)
    try:
        kinds = [r[0] for r in conn.execute("SELECT kind, entries FROM ranking_history")]
    finally:
        conn.close()
    assert kinds == ["deleted"]
    missing = casl("runs", "delete", "9999", "--profile", "ivy", db=db)
    assert missing.returncode == 2 and len(missing.stderr.strip().splitlines()) == 1
