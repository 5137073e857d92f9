"""The command line's contract, each row as a real process: bad input is one line on stderr and
exit code 2, never a traceback and never a hang; nothing is created by a refused command; ``casl
serve`` refuses what it cannot serve and stops cleanly on SIGTERM; the simulate -> fit ->
evaluate -> import chain of the README runs."""

from __future__ import annotations

import json
import os
import pty
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

CASL = [sys.executable, "-m", "casl"]
ROOT = Path(__file__).resolve().parents[1]  # this checkout's casl, wherever a test runs from


def casl(
    *argv: str,
    cwd: Path | None = None,
    stdin: str = "",
    env: dict[str, str] | None = None,
    timeout: float = 60.0,
) -> subprocess.CompletedProcess[str]:
    full_env = {k: v for k, v in os.environ.items() if k not in ("CASL_PIN", "CASL_DB")}
    full_env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p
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
        ["dataset", "from-csv", "{out}/missing.csv", "-o", "{out}/d.json"],
        ["dataset", "from-csv", "{model}", "-o", "{out}/d.json", "--dt", "0"],
        ["dataset", "from-csv", "{model}", "-o", "{out}/d.json"],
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


@pytest.fixture(scope="module")
def fitted(chain) -> Path:
    """``chain`` with ``m.json`` fitted to ``d.json``, ``door_model.json`` learned in doorway
    and ``mars.json``, ``d.json`` naming a world nobody bundled."""
    for argv in (
        ["fit", "d.json", "-o", "m.json"],
        ["simulate", "doorway", "--runs", "4", "-o", "door.json"],
        ["fit", "door.json", "-o", "door_model.json"],
    ):
        done = casl(*argv, cwd=chain)
        assert done.returncode == 0, done.stderr
    doc = json.loads((chain / "d.json").read_text())
    (chain / "mars.json").write_text(json.dumps({**doc, "world": "mars"}))
    return chain


# The table of bad inputs: each is one line on stderr naming the bound or the mismatch, exit 2.
BAD_INPUTS = [
    (["fit", "d.json", "-o", "x.json", "--sigma", "1e-9"], "give sigma of at least 0.005"),
    (["fit", "d.json", "-o", "x.json", "--sigma", "1e-5"], "more than the 2,000,000 a fit can"),
    (["fit", "d.json", "-o", "x.json", "--sigma", "1e200"], "give sigma of at most"),
    (["fit", "d.json", "-o", "x.json", "--sigma", "1e308"], "over 100 x the runs' extent"),
    (["fit", "d.json", "-o", "x.json", "--C", "1e8"], "less than or equal to 1000000 (beyond"),
    (["fit", "d.json", "-o", "x.json", "--alpha", "1e308"], "--alpha"),
    (["fit", "d.json", "-o", "x.json", "--merge", "1e-300"], "--merge: should be 0"),
    (["fit", "d.json", "-o", "x.json", "--world", "doorway"], "in world 'paper', not 'doorway'"),
    (["fit", "mars.json", "-o", "x.json"], "world 'mars' (the dataset's): no world called"),
    (["fit", "d.json", "-o", "x.json", "--world", "mars"], "world 'mars': no world called"),
    (["simulate", "paper", "--runs", "1000000000000", "-o", "x.json"], "from 1 to 10,000"),
    (["paper", "--out", "out", "--successes", "100000"], "from 0 to 1,000 (the paper has"),
    (["evaluate", "m.json", "--world", "paper", "--level", "1e9"], "argument --level"),
    (["evaluate", "m.json", "--world", "paper", "--level", "-1"], "h < 0 is where the model"),
    (["evaluate", "m.json", "--world", "paper", "--level", "1000"], "no floor of world 'paper'"),
    (["evaluate", "m.json", "--world", "paper", "--episodes", "10000000"], "from 1 to 10,000"),
    (["evaluate", "m.json", "--world", "paper", "--time-limit", "1e9"], "an hour of driving"),
    (["evaluate", "m.json", "--world", "paper", "--alpha", "1e308"], "argument --alpha"),
    (["evaluate", "door_model.json", "--world", "paper"], "learned in world 'doorway', not"),
    (["verify", "m.json", "--world", "paper", "--cell", "100"], "half the smaller side"),
    (["verify", "door_model.json", "--world", "paper"], "learned in world 'doorway', not"),
    (["verify", "m.json", "--world", "paper", "--min-cell", "1e-9"], "below cell / 16"),
    (["verify", "m.json", "--world", "paper", "--min-cell", "1"], "--min-cell: min_cell 1"),
    (["suggest", "d.json", "--world", "paper", "-k", "1000"], "from 1 to 100 (each is read"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_the_table_of_bad_inputs_each_one_line_naming_the_bound_exit_2(fitted, argv, message):
    done = casl(*argv, cwd=fitted, timeout=60)
    assert_one_line_exit_2(done, message)
    assert not (fitted / "x.json").exists() and not (fitted / "out").exists()


def test_a_width_wider_than_the_runs_is_fitted_with_a_warning_that_it_is_useless(fitted):
    done = casl("fit", "d.json", "-o", "wide.json", "--sigma", "100", cwd=fitted)
    assert done.returncode == 0, done.stderr
    assert "warning: sigma 100 is wider than the runs' extent" in done.stderr


def test_the_paper_without_failures_says_there_was_nothing_to_blame(tmp_path):
    done = casl("paper", "--out", str(tmp_path / "p"), "--failures", "0", "--successes", "3")
    assert done.returncode == 0, done.stderr
    assert "no failed runs, no contacts to blame" in done.stdout and "100 %" not in done.stdout


def test_ctrl_c_while_a_command_imports_is_one_line_and_exit_130(tmp_path):
    fake = tmp_path / "fake" / "matplotlib"  # casl paper's figure imports it
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise KeyboardInterrupt\n")
    done = casl("paper", "--out", str(tmp_path / "p"), env={"PYTHONPATH": f"{fake.parent}:{ROOT}"})
    assert done.returncode == 130, done.stderr
    assert done.stderr == "casl: interrupted (paper)\n"


def _stderr_on_a_terminal(argv: list[str], cwd: Path) -> tuple[int, str]:
    """Run ``casl ARGV`` with stderr on a pseudo-terminal, as a person at a terminal sees it."""
    master, slave = pty.openpty()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        done = subprocess.run(
            [*CASL, *argv], cwd=cwd, stdout=subprocess.PIPE, stderr=slave, env=env, timeout=120
        )
        os.close(slave)
        seen = b""
        while select.select([master], [], [], 0)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the terminal's far end closed: everything was read
                break
            if not chunk:
                break
            seen += chunk
    finally:
        os.close(master)
    return done.returncode, seen.decode()


@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_long_work_shows_a_bar_on_a_terminal_but_not_in_a_pipe_or_with_quiet(fitted, command):
    argv = {
        "simulate": ["simulate", "paper", "--runs", "3", "-o", "bar.json"],
        "evaluate": ["evaluate", "m.json", "--world", "paper", "--episodes", "2"],
    }[command]
    code, terminal = _stderr_on_a_terminal(argv, fitted)
    assert code == 0 and "] 1/" in terminal and "\r" in terminal, terminal
    code, quiet = _stderr_on_a_terminal([*argv, "--quiet"], fitted)
    assert code == 0 and quiet == ""
    piped = casl(*argv, cwd=fitted)
    assert piped.returncode == 0 and piped.stderr == ""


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


@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "d.json", "-o", "nodir/m.json"],
        ["simulate", "paper", "--runs", "400", "-o", "nodir/d.json"],
        ["paper", "--out", "d.json/out"],
        ["export", "--profile", "P", "-o", "nodir/e.json", "--db", "nodir.db"],
    ],
)
def test_an_output_path_that_cannot_be_written_fails_before_the_work(chain, argv):
    done = casl(*argv, cwd=chain, timeout=30)
    assert_one_line_exit_2(done, "cannot write")
    assert done.stdout == ""  # not even the settings line: nothing was read or fitted
    assert ".tmp" not in done.stderr


def test_an_output_symlink_or_fifo_is_written_through_not_replaced(chain, tmp_path):
    (tmp_path / "link.json").symlink_to("real.json")
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    for target in ("link.json", "pipe.json"):
        done = casl("fit", str(chain / "d.json"), "-o", target, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    reader.join(timeout=30)
    assert (tmp_path / "link.json").is_symlink() and fifo.is_fifo()
    assert json.loads((tmp_path / "real.json").read_text())["format"] == "casl.model/v2"
    assert json.loads(got[0])["format"] == "casl.model/v2"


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
    assert_one_line_exit_2(
        casl("profiles", "delete", "Q", "--yes", "--db", db), "stdin", "CASL_PIN"
    )
    by_env = casl("profiles", "delete", "Q", "--yes", "--db", db, env={"CASL_PIN": "2468"})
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
