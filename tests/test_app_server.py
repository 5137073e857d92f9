"""app.server without a browser: binding, the share tunnel, the tick, the CLI entry points."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
import time
from collections import deque
from pathlib import Path
from types import SimpleNamespace

import pytest

import app
import casl
from app import viser_compat
from app.server import CaslApp, main
from app.session import DT
from app.viser_compat import share_tunnel_refused
from casl.cli import build_parser


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    with CaslApp(port=0, db=tmp_path_factory.mktemp("srv") / "casl.db", fit_processes=False) as a:
        yield a


def test_binds_to_loopback_by_default_on_the_port_asked(running):
    assert running.server.get_host() == "127.0.0.1"
    assert running.port > 0 and running.url == f"http://127.0.0.1:{running.port}"


def test_share_tunnel_cannot_be_requested(running):
    assert share_tunnel_refused(running.server)


class _Recorder:
    """A stand-in tab that records the tick numbers it is given; one tick can stall."""

    id = -1
    token = None

    def __init__(self, stall_at: int | None = None, stall: float = 0.0):
        self.ks: list[int] = []
        self.stall_at, self.stall = stall_at, stall

    def tick_begin(self, k: int) -> None:
        self.ks.append(k)
        if len(self.ks) == self.stall_at:
            time.sleep(self.stall)


def _with_recorder(running, recorder, n_ticks: int, timeout: float = 30.0) -> None:
    with running._lock:
        running.sessions[-1] = recorder
    try:
        deadline = time.monotonic() + timeout
        while len(recorder.ks) < n_ticks and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        with running._lock:
            running.sessions.pop(-1, None)


def test_every_tab_gets_every_tick_in_order(running):
    start = running.ticks
    recorder = _Recorder()
    _with_recorder(running, recorder, n_ticks=20)
    ks = recorder.ks
    assert len(ks) >= 20 and running.ticks - start >= 20
    assert ks == list(range(ks[0], ks[0] + len(ks)))  # no tick skipped, none repeated


def test_a_stalled_tick_counts_as_missed_deadlines_and_the_loop_goes_on(running):
    # Rates and latency figures are bench/app_load.py's; here only the rule: a tick that starts
    # more than one period late is counted as missed, and ticks keep coming after a stall.
    before = running.tick_stats().get("missed", 0.0)
    recorder = _Recorder(stall_at=3, stall=5 * DT)
    _with_recorder(running, recorder, n_ticks=10)
    assert len(recorder.ks) >= 10
    assert running.tick_stats()["missed"] >= before + 1
    stalled = recorder.ks[2]  # the tick that slept: the one after it started late
    assert running.tick_lateness[stalled + 1] > DT


def test_a_tick_is_missed_when_it_starts_more_than_one_period_late():
    """``missed`` counts the ticks that started more than ``DT`` after their time, no others."""
    timings = SimpleNamespace(
        tick_durations=deque([0.001] * 5),
        tick_lateness=deque([0.0, 0.5 * DT, 0.99 * DT, 1.01 * DT, 4 * DT]),
    )
    assert CaslApp.tick_stats(timings)["missed"] == 2  # type: ignore[arg-type]


def test_resume_tokens_are_random_and_forgettable(running):
    tokens = {running.new_token() for _ in range(100)}
    assert len(tokens) == 100 and all(len(t) >= 40 for t in tokens)
    assert running.resume("not-a-token") is None
    running.store.create_profile("tokens")
    hub = running.hub_for(running.store.open_profile("tokens"))
    token = running.new_token()
    running.remember(token, hub, "paper", None)
    assert running.resume(token) == (hub, "paper", None)
    running.forget(token)
    assert running.resume(token) is None


def test_main_is_typed_with_loopback_defaults():
    sig = inspect.signature(main)
    assert sig.parameters["host"].default == "127.0.0.1"
    assert sig.parameters["port"].default == 8080
    assert sig.parameters["db"].default is None
    assert app.main is main


def test_casl_serve_is_the_apps_command_and_parses_its_options():
    args = build_parser().parse_args(["serve", "--port", "0", "--db", "x.db"])
    assert (args.host, args.port, args.db) == ("127.0.0.1", 0, "x.db")
    assert args.func.__module__ == "app.cli"  # registered through the casl.commands entry point


def test_the_library_and_its_cli_do_not_import_viser():
    code = (
        "import sys, casl; assert 'app' not in sys.modules; import casl.cli; "
        "casl.cli.build_parser(); sys.exit(1 if 'viser' in sys.modules else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_no_library_module_imports_the_app():
    root = Path(casl.__file__).parent
    importers = sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*.py")
        if re.search(r"^\s*(from app\b|import app\b)", p.read_text(), re.M)
    )
    assert importers == []


def test_python_m_app_help():
    out = subprocess.run(
        [sys.executable, "-m", "app", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "--host" in out and "--port" in out and "--db" in out


def test_python_m_app_usage_error_is_one_line_on_stderr(capsys):
    from app.__main__ import run

    with pytest.raises(SystemExit) as exit_info:
        run(["--port", "not-a-port"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert err.count("\n") == 1 and "not a port number" in err and "usage:" not in err


def test_private_viser_api_stays_in_the_adapter():
    root = Path(app.__file__).parent
    users = sorted(
        p.relative_to(root).as_posix()
        for p in root.rglob("*.py")
        if re.search(r"viser\._|from viser import _|\._websock_server", p.read_text())
    )
    assert users == ["viser_compat.py"]


def test_viser_version_check_reads_release_numbers():
    assert viser_compat._parse("1.0.27") == (1, 0, 27)
    assert viser_compat._parse("1.1.0rc1") == (1, 1, 0)
    assert viser_compat.VISER_MIN <= viser_compat.VISER_VERSION


@pytest.mark.parametrize(
    ("host", "url"),
    [("127.0.0.1", "http://127.0.0.1:8080"), ("::1", "http://[::1]:8080")],
)
def test_the_address_printed_on_start_can_be_opened(host, url):
    from app.server import http_url

    assert http_url(host, 8080) == url


def test_serve_says_on_start_that_it_makes_a_new_database(tmp_path, capsys):
    from app.cli import announce_new_database

    announce_new_database(str(tmp_path / "typo" / "x.db"))
    err = capsys.readouterr().err
    assert "no database at" in err and "making a new, empty one" in err
    assert f"the folder {str(tmp_path / 'typo')!r}" in err and not (tmp_path / "typo").exists()
    (tmp_path / "x.db").write_bytes(b"")
    announce_new_database(str(tmp_path / "x.db"))
    assert capsys.readouterr().err == ""


def test_one_wake_holds_every_clients_messages_and_wakes_the_loop_once():
    """The tick's drawing for many tabs: nothing goes out while it draws, then one callback on
    viser's event loop tells every client's sender (instead of one wake per message)."""
    import asyncio
    import threading

    from viser import _messages
    from viser.infra._async_message_buffer import AsyncMessageBuffer

    loop = asyncio.new_event_loop()
    runner = threading.Thread(target=loop.run_forever, daemon=True)
    runner.start()
    wakes = []
    original = loop.call_soon_threadsafe
    loop.call_soon_threadsafe = lambda *a: (wakes.append(a[0]), original(*a))  # type: ignore[method-assign]
    buffers = [AsyncMessageBuffer(loop, persistent_messages=False) for _ in range(3)]
    clients = [
        SimpleNamespace(_websock_connection=SimpleNamespace(get_message_buffer=lambda b=b: b))
        for b in buffers
    ]
    try:
        with viser_compat.one_wake(clients) as held:
            assert held
            for b in buffers:
                for i in range(4):
                    b.push(_messages.SetPositionMessage("/chair", (float(i), 0.0, 0.0)))
                assert b.atomic_counter == 1  # the sender leaves an atomic block alone
            assert wakes == []
        assert len(wakes) == 1 and all(b.atomic_counter == 0 for b in buffers)
        done = threading.Event()
        loop.call_soon_threadsafe(done.set)
        assert done.wait(5)  # the wake ran before this
        assert all(b.message_event.is_set() for b in buffers)
    finally:
        loop.call_soon_threadsafe(loop.stop)
        runner.join(5)
        loop.close()
