"""The command line's contract, each row as a real process: bad input is one line on stderr and
exit code 2, never a traceback and never a hang; nothing is created by a refused command; ``casl
serve`` refuses what it cannot serve and stops cleanly on SIGTERM; the simulate -> fit ->
evaluate -> import chain of the README runs."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

CASL = [sys.executable, "-m", "casl"]
ROOT = Path(__file__).resolve().parents[1]


def casl(
    *argv: str,
    cwd: Path | None = None,
    stdin: str = "",
    env: dict[str, str] | None = None,
    timeout: float = 60.0,
) -> subprocess.CompletedProcess[str]:
    full_env = {k: v for k, v in os.environ.items() if k not in ("CASL_PIN", "CASL_DB")}
    # this source tree's casl, whatever the folder it runs in (not another checkout's install)
    full_env["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])
    )
    full_env.update(env or {})
    return subprocess.run(
        [*CASL, *argv],
        cwd=cwd,
        input=stdin,
        capture_output=True,
        text=True,
        env=full_env,
        timeout=timeout,
        check=False,
    )


def assert_one_line_exit_2(done: subprocess.CompletedProcess[str], *fragments: str) -> None:
    err = done.stderr
    assert done.returncode == 2, (done.returncode, err)
    assert "Traceback" not in err and err.count("\n") == 1 and err.endswith("\n"), err
    for fragment in fragments:
        assert fragment in err, err


# ---- bad options --------------------------------------------------------------------------


@pytest.mark.parametrize("port", ["99999", "65536", "-1"])
def test_serve_refuses_a_port_outside_the_range(port):
    assert_one_line_exit_2(casl("serve", "--port", port, timeout=20), "--port", "0..65535")


@pytest.mark.parametrize(
    ("host", "message"),
    [
        ("10.255.255.1", "not an address of this machine"),
        ("no-such-host.invalid", "cannot resolve"),
    ],
)
def test_serve_refuses_a_host_it_cannot_listen_on_quickly(tmp_path, host, message):
    start = time.monotonic()
    done = casl("serve", "--host", host, "--port", "0", "--db", str(tmp_path / "x.db"), timeout=30)
    assert_one_line_exit_2(done, host, message)
    assert time.monotonic() - start < 20
    assert not (tmp_path / "x.db").exists()


def test_serve_refuses_a_port_in_use_instead_of_moving_to_the_next(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = casl("serve", "--port", str(port), "--db", str(tmp_path / "x.db"), timeout=30)
    assert_one_line_exit_2(done, f"--port {port}", "already in use")


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "{model}", "--world", "paper", "--seed", "-1"],
        ["paper", "--out", "{out}", "--seed", "-3"],
        ["paper", "--out", "{out}", "--failures", "-1"],
        ["paper", "--out", "{out}", "--successes", "0", "--failures", "0"],
        ["fit"],
        ["fit", "{model}"],
        ["simulate", "paper", "--runs", "0", "-o", "{out}/d.json"],
        ["simulate", "paper", "--seed", "-2", "-o", "{out}/d.json"],
        ["simulate", "no-such-world", "-o", "{out}/d.json"],
        ["simulate", "-o", "{out}/d.json"],
        ["simulate", "paper", "--world", "doorway", "-o", "{out}/d.json"],
        ["nonsense"],
    ],
)
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(tmp_path, argv):
    model = tmp_path / "m.json"
    model.write_text("{}")
    out = tmp_path / "out"
    done = casl(*(a.format(model=model, out=out) for a in argv), cwd=tmp_path)
    assert_one_line_exit_2(done, "error:")
    # nothing anywhere: neither the output asked for nor a file in the folder it ran in
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]


# ---- files --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chain(tmp_path_factory) -> Path:
    """``casl simulate paper --runs 8 --seed 0 -o d.json`` (shared by the tests below)."""
    where = tmp_path_factory.mktemp("chain")
    done = casl("simulate", "paper", "--runs", "8", "--seed", "0", "-o", "d.json", cwd=where)
    assert done.returncode == 0, done.stderr
    assert "8 runs in 'paper'" in done.stdout
    return where


def test_simulate_takes_the_world_as_world_too_as_the_other_commands_name_it(chain):
    done = casl("simulate", "--world", "paper", "--runs", "8", "-o", "w.json", cwd=chain)
    assert done.returncode == 0, done.stderr
    assert (chain / "w.json").read_bytes() == (chain / "d.json").read_bytes()


@pytest.mark.parametrize(
    ("output", "message"), [("missing/m.json", "does not exist"), (".", "it is a folder")]
)
def test_output_errors_name_the_users_path(chain, output, message):
    done = casl("fit", "d.json", "-o", output, cwd=chain)
    assert_one_line_exit_2(done, repr(output), message)
    assert ".tmp" not in done.stderr


def test_listing_a_database_in_a_missing_folder_is_refused_and_creates_nothing(tmp_path):
    db = tmp_path / "missing" / "dir" / "x.db"
    assert_one_line_exit_2(casl("profiles", "list", "--db", str(db)), "does not exist")
    assert not (tmp_path / "missing").exists()
    assert casl("profiles", "list", "--db", str(tmp_path / "x.db")).returncode == 0
    assert (
        list(tmp_path.iterdir()) == []
    )  # listing a missing database in a real folder: nothing made
    fresh = casl("profiles", "list", env={"XDG_DATA_HOME": str(tmp_path / "data")})
    assert fresh.returncode == 0 and "no profiles" in fresh.stdout  # a new user's default path
    assert list(tmp_path.iterdir()) == []


def test_simulate_fit_evaluate_import_chain(chain):
    data = json.loads((chain / "d.json").read_text())
    assert data["format"] == "casl.dataset/v1" and data["dynamics"] == "unicycle"
    assert len(data["demonstrations"]) == 8
    fit = casl("fit", "d.json", "-o", "m.json", cwd=chain)
    assert fit.returncode == 0 and "optimal" in fit.stdout, fit.stderr
    evaluation = casl(
        "evaluate", "m.json", "--world", "paper", "--episodes", "5", "--json", cwd=chain
    )
    assert evaluation.returncode == 0, evaluation.stderr
    report = json.loads(evaluation.stdout)
    assert (report["world"], report["episodes"]) == ("paper", 5)
    for side in ("unfiltered", "filtered"):  # the same 5 episodes, with and without the assist
        assert report[side]["episodes"] == 5 and report[side]["filtered"] == (side == "filtered")
        rates = [report[side][k] for k in ("collision_rate", "goal_rate", "timeout_rate")]
        assert all(0 <= r <= 1 for r in rates) and sum(rates) == pytest.approx(1.0)
    assert report["filtered"]["collision_rate"] <= report["unfiltered"]["collision_rate"]
    assert report["filtered"]["mean_intervention"] > 0  # the assist did act
    create = casl("profiles", "create", "P", "--db", "x.db", cwd=chain)
    assert create.returncode == 0, create.stderr
    imported = casl("import", "d.json", "--profile", "P", "--db", "x.db", cwd=chain)
    assert imported.returncode == 0 and "imported 8 runs" in imported.stdout, imported.stderr
    listing = casl("profiles", "list", "--db", "x.db", cwd=chain)
    assert listing.stdout.splitlines()[1].split()[:2] == ["P", "8"]


# ---- PINs ---------------------------------------------------------------------------------


def test_a_pin_comes_from_stdin_when_it_is_not_a_terminal(chain, tmp_path):
    db = str(tmp_path / "pins.db")
    created = casl("profiles", "create", "Q", "--pin", "--db", db, stdin="2468\n")
    assert created.returncode == 0 and "with a PIN" in created.stdout, created.stderr
    imported = casl("import", str(chain / "d.json"), "--profile", "Q", "--db", db, stdin="2468\n")
    assert imported.returncode == 0, imported.stderr
    wrong = casl(
        "export", "--profile", "Q", "-o", str(tmp_path / "e.json"), "--db", db, stdin="1111\n"
    )
    assert_one_line_exit_2(wrong, "wrong PIN")
    assert_one_line_exit_2(casl("profiles", "delete", "Q", "--db", db), "stdin", "CASL_PIN")
    by_env = casl("profiles", "delete", "Q", "--db", db, env={"CASL_PIN": "2468"})
    assert by_env.returncode == 0 and "deleted profile 'Q'" in by_env.stdout, by_env.stderr


# ---- serve: start and stop ----------------------------------------------------------------


def _wait_for(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def _solver_started(pid: int) -> bool:
    """Whether ``pid`` has a child process spawned by multiprocessing other than its resource
    tracker: the fit service's solver process (Linux: read from /proc)."""
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        for child in children.read_text().split():
            try:
                cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            except OSError:  # gone meanwhile
                continue
            if b"multiprocessing" in cmdline and b"resource_tracker" not in cmdline:
                return True
    return False


@pytest.mark.slow
def test_serve_stops_cleanly_on_sigterm(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "CASL_DB"}
    proc = subprocess.Popen(
        [*CASL, "serve", "--port", "0", "--db", str(tmp_path / "s.db")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60
        line = ""
        while "CASL is running at" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert "CASL is running at" in line
        # SIGTERM once the solver process has started, as it does on a real start
        assert _wait_for(lambda: _solver_started(proc.pid), 60), "no solver process"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, (proc.returncode, err)
    assert "CASL is stopping" in out
    assert "leaked semaphore" not in err and "Traceback" not in err, err
