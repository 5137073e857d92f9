"""``casl profiles | import | export | fit --profile``: one line per error, exit 2, database unchanged."""

from __future__ import annotations

import io
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

import casl
from casl.cli import main


@pytest.fixture
def db(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.delenv("CASL_PIN", raising=False)
    monkeypatch.setattr("sys.stdin", io.StringIO(""))  # not a terminal, and no PIN on it
    return tmp_path / "cli.db"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def rows(path: Path) -> list[str]:
    conn = sqlite3.connect(path)
    try:
        return list(conn.iterdump())
    finally:
        conn.close()


@pytest.fixture
def paper_file(tmp_path: Path, paper_data: casl.Dataset) -> Path:
    path = tmp_path / "paper.json"
    paper_data.save(path)
    return path


def test_create_list_delete_profiles(db: Path, capsys):
    assert run(capsys, "profiles", "create", "alice", "--db", str(db))[0] == 0
    assert run(capsys, "profiles", "create", "bob", "--db", str(db))[0] == 0
    code, out, _ = run(capsys, "profiles", "list", "--db", str(db))
    assert code == 0 and [line.split()[0] for line in out.splitlines()] == ["NAME", "alice", "bob"]
    assert run(capsys, "profiles", "delete", "alice", "--yes", "--db", str(db))[0] == 0
    code, out, _ = run(capsys, "profiles", "list", "--db", str(db))
    assert "alice" not in out and "bob" in out


def test_casl_db_is_the_default_database(db: Path, capsys, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("CASL_DB", str(db))
    assert run(capsys, "profiles", "create", "cleo")[0] == 0
    assert [p.name for p in casl.Store(db).list_profiles()] == ["cleo"]


def test_import_export_and_fit_a_profile(db: Path, capsys, paper_file: Path, tmp_path: Path):
    run(capsys, "profiles", "create", "dan", "--db", str(db))
    code, out, _ = run(capsys, "import", str(paper_file), "--profile", "dan", "--db", str(db))
    assert code == 0 and "imported 14 runs" in out
    out_file = tmp_path / "back.json"
    assert run(capsys, "export", "--profile", "dan", "-o", str(out_file), "--db", str(db))[0] == 0
    back = json.loads(out_file.read_text())
    assert [d.pop("number") for d in back["demonstrations"]] == list(range(1, 15))  # "Run 1"...
    assert back == json.loads(paper_file.read_text())

    code, _, err = run(
        capsys,
        "export",
        "--profile",
        "dan",
        "-o",
        str(tmp_path / "m.json"),
        "--model",
        "--db",
        str(db),
    )
    assert code == 2 and "casl fit --profile dan" in err and not (tmp_path / "m.json").exists()
    code, out, _ = run(capsys, "fit", "--profile", "dan", "--db", str(db))
    settings, result = out.splitlines()
    assert (
        code == 0
        and settings.startswith("settings: ")
        and "stored as model 1 of profile 'dan'" in result
    )
    assert (
        run(
            capsys,
            "export",
            "--profile",
            "dan",
            "-o",
            str(tmp_path / "m.json"),
            "--model",
            "--db",
            str(db),
        )[0]
        == 0
    )
    model = casl.load_model(tmp_path / "m.json")
    assert model.h([[0.5, 0.4]])[0] < 0  # the paper obstacle's centre


def test_pin_from_casl_pin_and_refusals(
    db: Path, capsys, monkeypatch: pytest.MonkeyPatch, paper_file: Path
):
    monkeypatch.setenv("CASL_PIN", "8642")
    assert run(capsys, "profiles", "create", "eva", "--pin", "--db", str(db))[0] == 0
    assert run(capsys, "import", str(paper_file), "--profile", "eva", "--db", str(db))[0] == 0
    monkeypatch.setenv("CASL_PIN", "0000")
    code, _, err = run(capsys, "profiles", "delete", "eva", "--yes", "--db", str(db))
    assert code == 2 and err.startswith("casl profiles: error: wrong PIN") and err.count("\n") == 1
    monkeypatch.delenv("CASL_PIN")
    code, _, err = run(capsys, "export", "--profile", "eva", "-o", "x.json", "--db", str(db))
    assert code == 2 and "CASL_PIN" in err
    assert casl.Store(db).profile_info("eva").n_runs == 14


def demo_dict(**changes) -> dict:
    demo = {
        "id": "d0",
        "label": "safe",
        "reward": 1.0,
        "states": [[0, 0], [1, 1]],
        "controls": [[1, 1], [1, 1]],
    }
    demo.update(changes)
    return demo


def document(*demos: dict) -> dict:
    return {
        "format": "casl.dataset/v1",
        "dynamics": "single_integrator",
        "dt": 0.1,
        "demonstrations": [demo_dict(id="fine"), *demos],
    }


BAD_FILES = [
    ("not json {", None),
    ("[1, 2, 3]", None),
    (json.dumps({**document(), "format": "casl.dataset/v0"}), "format"),
    (json.dumps(document(demo_dict(reward="lots"))), "reward"),
    (json.dumps(document(demo_dict(states=[["a", "b"], ["c", "d"]]))), "states"),
    (json.dumps(document(demo_dict(states=[[1, 2], [3]]))), "states"),
    (json.dumps(document(demo_dict(label="heroic"))), "label"),
    (json.dumps(document(demo_dict(label="failure", reward=0.5))), "reward"),
    (json.dumps(document(demo_dict(dt=-1))), "dt"),
    (json.dumps(document(demo_dict(id="fine"))), "id"),
    (json.dumps(document(demo_dict(rank=10**30))), "rank"),
    (json.dumps(document(demo_dict(world="<script>alert(1)</script>"))), "world"),
    (json.dumps(document(demo_dict(assist="maybe"))), "assist"),
    (json.dumps(document(demo_dict())).replace("1.0", "1e400"), "reward"),
    (
        json.dumps(document(demo_dict(states=[[0, 0], [1, 1e308]]))).replace("1e+308", "1e999"),
        "states",
    ),
    (json.dumps(document(demo_dict(metadata={"x": 1}))).replace('"x": 1', '"x": NaN'), "metadata"),
    (json.dumps({**document(), "dt": "fast"}), "dt"),
]


@pytest.mark.parametrize(("text", "field"), BAD_FILES)
def test_a_bad_file_is_refused_in_one_line_and_changes_nothing(
    db: Path, capsys, tmp_path: Path, text, field
):
    run(capsys, "profiles", "create", "finn", "--db", str(db))
    before = rows(db)
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    code, out, err = run(capsys, "import", str(bad), "--profile", "finn", "--db", str(db))
    assert code == 2 and out == ""
    assert err.startswith("casl import: error: ") and err.count("\n") == 1, err
    if field is not None:
        assert repr(field) in err
    if field not in (None, "format", "dt"):  # a demonstration's fault: the message names it
        assert "demonstration 'd0'" in err or "demonstration 'fine'" in err
    assert rows(db) == before


@pytest.mark.parametrize("name", ["'; DROP TABLE profiles; --", "<b>bold</b>", "x" * 300, ""])
def test_hostile_profile_names_on_the_command_line(db: Path, capsys, name: str):
    run(capsys, "profiles", "create", "gail", "--db", str(db))
    before = rows(db)
    for argv in (
        ["profiles", "create", name],
        ["profiles", "delete", name],
        ["export", "--profile", name, "-o", "x.json"],
    ):
        code, _, err = run(capsys, *argv, "--db", str(db))
        assert code == 2 and err.count("\n") == 1 and "profile name" in err
    assert rows(db) == before


def test_a_missing_profile_is_one_line(db: Path, capsys, paper_file: Path):
    run(capsys, "profiles", "create", "somebody", "--db", str(db))
    code, _, err = run(capsys, "import", str(paper_file), "--profile", "nobody", "--db", str(db))
    assert (
        code == 2
        and err
        == "casl import: error: no profile called 'nobody'; create it with `casl profiles create`\n"
    )


def test_fit_of_a_profile_without_runs_is_one_line(db: Path, capsys):
    run(capsys, "profiles", "create", "hana", "--db", str(db))
    code, _, err = run(capsys, "fit", "--profile", "hana", "--db", str(db))
    assert code == 2 and err.count("\n") == 1 and "no demonstrations" in err
    assert casl.Store(db).profile_info("hana").n_models == 0


def test_the_dataset_and_the_profile_exclude_each_other(db: Path, capsys, paper_file: Path):
    run(capsys, "profiles", "create", "ida", "--db", str(db))
    code, _, err = run(capsys, "fit", str(paper_file), "--profile", "ida", "--db", str(db))
    assert code == 2 and "not both" in err


def test_a_profile_and_its_export_fit_the_same_model_with_its_worlds_settings(
    db: Path, capsys, tmp_path: Path
):
    runs = tmp_path / "door.json"
    casl.scripted_dataset(casl.World.load("doorway"), n_runs=4, seed=0).save(runs)
    assert run(capsys, "profiles", "create", "dora", "--db", str(db))[0] == 0
    assert run(capsys, "import", str(runs), "--profile", "dora", "--db", str(db))[0] == 0
    code, from_profile, err = run(
        capsys, "fit", "--profile", "dora", "--db", str(db), "-o", str(tmp_path / "p.json")
    )
    assert code == 0, err
    exported = tmp_path / "e.json"
    assert run(capsys, "export", "--profile", "dora", "-o", str(exported), "--db", str(db))[0] == 0
    assert json.loads(exported.read_text())["world"] == "doorway"  # the export keeps it
    code, from_file, err = run(capsys, "fit", str(exported), "-o", str(tmp_path / "f.json"))
    assert code == 0, err
    settings = from_profile.splitlines()[0]
    assert settings == from_file.splitlines()[0] and "(world doorway)" in settings
    a, b = casl.load_model(tmp_path / "p.json"), casl.load_model(tmp_path / "f.json")
    assert a.sigma == b.sigma == 0.25
    np.testing.assert_allclose(a.centers, b.centers)
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-9)


@pytest.mark.parametrize("first", ["wheelchair", "world-less"])
def test_runs_without_a_world_of_another_model_are_refused_so_the_profile_stays_fittable(
    db: Path, capsys, tmp_path: Path, paper_file: Path, first: str
):
    chair = tmp_path / "chair.json"
    casl.scripted_dataset(casl.World.load("paper"), n_runs=3, seed=0).save(chair)
    files = [chair, paper_file] if first == "wheelchair" else [paper_file, chair]
    assert run(capsys, "profiles", "create", "P", "--db", str(db))[0] == 0
    assert run(capsys, "import", str(files[0]), "--profile", "P", "--db", str(db))[0] == 0
    code, _, err = run(capsys, "import", str(files[1]), "--profile", "P", "--db", str(db))
    assert code == 2 and "runs without a world are fitted and exported only with all" in err
    code, out, err = run(capsys, "fit", "--profile", "P", "--db", str(db))
    assert code == 0 and "optimal" in out, err


def test_runs_rate_uses_the_apps_rule_and_export_carries_its_labels(
    db: Path, capsys, tmp_path: Path, rng: np.random.Generator
):
    run(capsys, "profiles", "create", "ivy", "--db", str(db))
    with casl.Store(db) as store:
        p = store.open_profile("ivy")
        first, *_, sixth = (
            p.add_run(
                (rng.normal(size=(5, 3)), rng.normal(size=(5, 2))),
                outcome="goal",
                dt=0.1,
                world="paper",
                clearance=c,
            )
            for c in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
        )
    code, out, err = run(
        capsys, "runs", "rate", str(first.id), "2", "--profile", "ivy", "--db", str(db)
    )
    assert code == 0, err
    assert "Run 1 in world 'paper'" in out and "too close" in out and "reward 0.45" in out
    out_file = tmp_path / "ivy.json"
    assert run(capsys, "export", "--profile", "ivy", "-o", str(out_file), "--db", str(db))[0] == 0
    runs = {d["id"]: d for d in json.loads(out_file.read_text())["demonstrations"]}
    assert (runs[first.name]["label"], runs[first.name]["reward"]) == ("semisafe", 0.45)
    assert (runs[sixth.name]["label"], runs[sixth.name]["reward"]) == ("safe", 0.8)  # unrated: a 3
    assert runs[first.name]["number"] == 1 and runs[sixth.name]["number"] == 6
    code, out, _ = run(capsys, "runs", "list", "--profile", "ivy", "--db", str(db))
    assert "Run 6" in out.splitlines()[-1]
    with pytest.raises(SystemExit) as exit_:
        main(["runs", "rate", str(first.id), "7", "--profile", "ivy", "--db", str(db)])
    assert exit_.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_a_database_on_read_only_media_is_listed_and_exported_and_changes_are_refused(
    db: Path, capsys, paper_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    assert run(capsys, "profiles", "create", "P", "--db", str(db))[0] == 0
    assert run(capsys, "import", str(paper_file), "--profile", "P", "--db", str(db))[0] == 0
    connect = sqlite3.connect

    def on_read_only_media(database, *args, uri=False, **kwargs):  # as SQLite fails there
        if not uri or "mode=ro" not in str(database):
            raise sqlite3.OperationalError("unable to open database file")
        return connect(database, *args, uri=uri, **kwargs)

    monkeypatch.setattr("casl.storage.connection.sqlite3.connect", on_read_only_media)
    monkeypatch.setattr("casl.cli.store.os.access", lambda *args, **kwargs: False)
    code, out, err = run(capsys, "profiles", "list", "--db", str(db))
    assert code == 0 and out.splitlines()[1].split()[:2] == ["P", "14"], err
    assert run(capsys, "runs", "list", "--profile", "P", "--db", str(db))[0] == 0
    code, out, err = run(
        capsys, "export", "--profile", "P", "-o", str(tmp_path / "e.json"), "--db", str(db)
    )
    assert code == 0 and len(casl.load_dataset(tmp_path / "e.json").demonstrations) == 14, err
    code, _, err = run(capsys, "import", str(paper_file), "--profile", "P", "--db", str(db))
    assert code == 2 and "it is read-only" in err


def test_a_store_opened_read_only_reads_and_refuses_every_change(db: Path, paper_data):
    with casl.Store(db) as store:
        store.create_profile("P")
        store.open_profile("P").import_dataset(paper_data)
    with casl.Store(db, read_only=True) as store:
        profile = store.open_profile("P")
        assert len(profile.runs()) == 14
        with pytest.raises(casl.StorageError, match="opened read-only"):
            store.create_profile("Q")


def test_deleting_a_profile_needs_yes_when_nobody_can_be_asked(db: Path, capsys, paper_file: Path):
    assert run(capsys, "profiles", "create", "P", "--db", str(db))[0] == 0
    assert run(capsys, "import", str(paper_file), "--profile", "P", "--db", str(db))[0] == 0
    code, _, err = run(capsys, "profiles", "delete", "P", "--db", str(db))
    assert code == 2 and "profile 'P' with its 14 runs and 0 models cannot be undone" in err
    assert "give --yes" in err and casl.Store(db).profile_info("P").n_runs == 14
    code, out, _ = run(capsys, "profiles", "delete", "P", "--yes", "--db", str(db))
    assert code == 0 and "with 14 runs and 0 models" in out


def test_runs_of_a_world_nobody_bundled_are_fitted_with_its_world_file(
    db: Path, capsys, tmp_path: Path
):
    world = casl.World.load("paper").to_json_dict()
    world["name"] = "mars"
    world_file = tmp_path / "mars_world.json"
    world_file.write_text(json.dumps(world))
    runs = casl.scripted_dataset(casl.World.load("paper"), n_runs=3, seed=0)
    runs_file = tmp_path / "mars.json"
    runs_file.write_text(json.dumps({**runs.to_json_dict(), "world": "mars"}))
    assert run(capsys, "profiles", "create", "M", "--db", str(db))[0] == 0
    assert run(capsys, "import", str(runs_file), "--profile", "M", "--db", str(db))[0] == 0
    code, _, err = run(capsys, "fit", "--profile", "M", "--db", str(db))
    assert code == 2 and "world 'mars' (the dataset's): no world called 'mars'" in err
    code, out, err = run(
        capsys, "fit", "--profile", "M", "--db", str(db), "--world", str(world_file)
    )
    assert code == 0 and "(world mars)" in out and "3 runs" in out, err
