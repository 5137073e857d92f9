"""Load benchmark of the CASL web app: refit latency, and 8 tabs driving at once.

Starts the app in this process (a temporary database, a free port) and connects *simulated
tabs*: Python websocket clients that speak viser's wire protocol the way the browser does (they
send the camera message that makes viser count a client as connected, answer ``localStorage``
reads, type into text fields, click buttons and trigger the drive commands the I/J/K/L keys
trigger, at the 20 Hz a held key or pad button sends). They decode every frame the server sends
and time the chair's pose messages as they arrive.

0. **Idle tick**: no tab open; the tick's rate (target 50 per second), work p95 (target <= 10 ms)
   and missed deadlines (ticks that started more than one period late). These figures were a
   test once; on a loaded machine they measure the machine, so they are reported here instead.
1. **Refit to floor**: one tab on a profile with 20 scripted runs rates a run (the "Felt safety"
   buttons) and waits for the new heat map (``/safety/heat``) to arrive; repeated ``--ratings``
   times. Target: within 1 s.
2. **Load**: ``--clients`` tabs (default 8) each open their own profile, start a run and drive
   in circles (``Forward and left``) for ``--seconds``; every ``--run-seconds`` each stops its run
   (stored, refit in the background) and starts another. Reported: the server's tick (work per
   50 Hz step) p50/p95/max and how late ticks start, and per tab the pose messages received per
   second while driving. Targets: tick p95 <= 10 ms with no missed deadline, every tab >= 15 Hz.
   Run twice in the same server, the baseline first: each tab ticked alone, its chair's own
   ``Simulator.step`` and its own wake of viser's event loop (``CaslApp(batch_ticks=False)``),
   then the batched tick (:func:`app.ticks.run_tick`); ``--no-baseline`` skips the first.
   ``--assist``: every profile starts with 12 scripted runs and its tabs drive with the *Safety
   assist* on (the filter in every step, the assist's paths drawn).

The simulated tabs run in this process, beside the server: their decoding competes with the
server's threads for the GIL, as a browser would not; ``--tabs-process`` runs them in a process
of their own (on the same two cores). The load average (other work on the machine) is printed
with the figures, and so is the tick thread's own CPU time per tick (its work without the waits
for the GIL and for a core).

    python bench/app_load.py [--clients 8] [--seconds 20] [--assist] [--no-baseline] [--tabs-process]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import viser
import zstandard
from websockets.sync.client import connect

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.server import CaslApp
from casl.data.world import World
from casl.simulation.drivers import scripted_dataset

CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (4.0, 4.0, 12.0),
    "fov": 1.3,
    "near": 0.01,
    "far": 1000.0,
    "image_height": 860,
    "image_width": 1280,
    "look_at": (4.0, 4.0, 0.0),
    "up_direction": (0.0, 1.0, 0.0),
}


class SimulatedTab(threading.Thread):
    """One browser tab, simulated at the protocol level (see the module docstring)."""

    def __init__(self, url: str):
        super().__init__(daemon=True)
        self.ws = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        self.uuids: dict[str, str] = {}  # label -> uuid of GUI elements and commands
        self.texts: dict[str, str] = {}  # uuid -> markdown
        self.pose_times: list[float] = []
        self.heat_times: list[float] = []
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._dz = zstandard.ZstdDecompressor()
        self.send(CAMERA)

    def send(self, message: dict[str, Any]) -> None:
        with self._send_lock:
            self.ws.send(msgspec.msgpack.encode(message))

    def run(self) -> None:
        while not self._stop.is_set():
            try:
                raw = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return
            now = time.monotonic()
            size = int.from_bytes(raw[:8], "little")
            compressed = int.from_bytes(raw[8:16], "little")
            frame = msgspec.msgpack.decode(
                self._dz.decompress(raw[16 : 16 + compressed], max_output_size=size)
            )
            for m in frame["messages"]:
                self._handle(m, now)

    def _handle(self, m: dict[str, Any], now: float) -> None:
        kind = m["type"]
        if kind == "LocalStorageGetItemRequestMessage":
            self.send(
                {
                    "type": "LocalStorageGetItemResponseMessage",
                    "value": None,
                    "error": None,
                    "request_uuid": m["request_uuid"],
                }
            )
        elif kind == "SetPositionMessage" and m.get("name") == "/chair":
            with self._lock:
                self.pose_times.append(now)
        elif m.get("name") == "/safety/heat" and kind.endswith("ImageMessage"):
            with self._lock:
                self.heat_times.append(now)
        elif "props" in m and isinstance(m["props"], dict):
            label = m["props"].get("label")
            if isinstance(label, str):
                with self._lock:
                    self.uuids[label] = m["uuid"]
            if "_markdown" in m["props"]:
                with self._lock:
                    self.texts[m["uuid"]] = m["props"]["_markdown"]
        elif kind == "GuiUpdateMessage" and "_markdown" in m.get("updates", {}):
            with self._lock:
                self.texts[m["uuid"]] = m["updates"]["_markdown"]

    # -- acting like a person ---------------------------------------------------------------

    def uuid(self, label: str, timeout: float = 20.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if label in self.uuids:
                    return self.uuids[label]
            time.sleep(0.02)
        raise TimeoutError(f"no control labelled {label!r}")

    def wait_text(self, needle: str, timeout: float = 30.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                hit = next((t for t in self.texts.values() if needle in t), None)
            if hit is not None:
                return hit
            time.sleep(0.02)
        raise TimeoutError(f"no text containing {needle!r}")

    def set_value(self, label: str, value: Any) -> None:
        self.send(
            {"type": "GuiUpdateMessage", "uuid": self.uuid(label), "updates": {"value": value}}
        )

    def click(self, label: str) -> None:
        self.set_value(label, True)

    def command(self, label: str) -> None:
        self.send({"type": "CommandTriggerMessage", "uuid": self.uuid(label)})

    def open_profile(self, name: str) -> None:
        self.set_value("Profile name", name)
        time.sleep(0.1)
        self.click("Open profile")
        self.wait_text("Runs: ")

    def close(self) -> None:
        self._stop.set()
        try:
            self.ws.close()
        except Exception:
            pass


def refit_latency(app: CaslApp, ratings: int) -> list[float]:
    """Seconds from a rating click to the new heat map arriving, on a 20-run profile."""
    world = World.load("paper")
    app.store.create_profile("bench-rank")
    profile = app.store.open_profile("bench-rank")
    profile.import_dataset(
        scripted_dataset(world, n_runs=20, seed=0).with_demonstrations(
            [
                d.model_copy(update={"world": "paper", "id": f"r{i}"})
                for i, d in enumerate(scripted_dataset(world, n_runs=20, seed=0).demonstrations)
            ]
        )
    )
    tab = SimulatedTab(f"ws://127.0.0.1:{app.port}")
    tab.start()
    try:
        tab.open_profile("bench-rank")
        tab.wait_text("model: fit 1", timeout=60)
        hub = next(s.hub for s in app.sessions.values() if s.hub is not None)
        time.sleep(1.0)
        out = []
        for i in range(ratings):
            before = len(tab.heat_times)
            fits = hub.view("paper").n_fits
            t0 = time.monotonic()
            tab.set_value("Felt safety", str(1 + (i % 5)))
            deadline = t0 + 30
            while (
                len(tab.heat_times) == before or hub.view("paper").n_fits == fits
            ) and time.monotonic() < deadline:
                time.sleep(0.005)
            out.append(tab.heat_times[-1] - t0 if len(tab.heat_times) > before else float("nan"))
            time.sleep(0.6)
        return out
    finally:
        tab.close()


def idle_ticks(app: CaslApp, seconds: float) -> dict[str, float]:
    """The tick of a server with no tab: ticks per second, work and lateness, missed deadlines."""
    app.tick_durations.clear()
    app.tick_lateness.clear()
    start, t0 = app.ticks, time.perf_counter()
    time.sleep(seconds)
    rate = (app.ticks - start) / (time.perf_counter() - t0)
    return {"rate_hz": rate, **app.tick_stats()}


def seed_profiles(app: CaslApp, clients: int, prefix: str) -> None:
    """Give each load profile 12 scripted runs, so that it has a model (and the assist a filter)."""
    world = World.load("paper")
    runs = scripted_dataset(world, n_runs=12, seed=0)
    for i in range(clients):
        app.store.create_profile(f"{prefix}-{i}")
        app.store.open_profile(f"{prefix}-{i}").import_dataset(
            runs.with_demonstrations(
                [
                    d.model_copy(update={"world": "paper", "id": f"s{j}"})
                    for j, d in enumerate(runs.demonstrations)
                ]
            )
        )


def drive_tabs(
    url: str,
    clients: int,
    seconds: float,
    run_seconds: float,
    prefix: str,
    assist: bool,
    started: Callable[[], None],
    stopped: Callable[[], None],
) -> list[float]:
    """Open ``clients`` tabs and drive them in circles (module docstring); calls ``started``
    when they start driving and ``stopped`` when they stop (the tabs still open); returns each
    tab's pose messages per second while driving."""
    tabs = [SimulatedTab(url) for _ in range(clients)]
    for t in tabs:
        t.start()
    for i, t in enumerate(tabs):
        t.open_profile(f"{prefix}-{i}")
    for t in tabs:
        t.set_value("Start pose", "4")
        t.set_value("Top speed", 0.3)  # circles of 0.3 m around start 4 stay clear of everything
    if assist:
        for t in tabs:  # every profile's first fit, one after the other in the solver process
            t.wait_text("model: fit 1", timeout=30 + 10 * clients)
            t.set_value("Safety assist", True)
    time.sleep(0.5)
    started()
    driving = {id(t): [] for t in tabs}  # (start, end) of each run, per tab
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        for t in tabs:
            t.click("Start run")
        run_started = time.monotonic()
        time.sleep(0.3)
        while time.monotonic() - run_started < run_seconds and time.monotonic() < t_end:
            for t in tabs:
                t.command("Forward and left")
            time.sleep(0.05)
        for t in tabs:
            driving[id(t)].append((run_started + 0.3, time.monotonic()))
            t.click("Stop run")
        time.sleep(0.5)
    stopped()
    rates = []
    for t in tabs:
        with t._lock:
            times = np.array(t.pose_times)
        count = sum(int(np.sum((times >= a) & (times <= b))) for a, b in driving[id(t)])
        rates.append(count / sum(b - a for a, b in driving[id(t)]))
    for t in tabs:
        t.close()
    return rates


def _tabs_process(conn: Connection, *args: Any) -> None:
    """The simulated tabs in a process of their own (``--tabs-process``)."""
    rates = drive_tabs(*args, started=lambda: conn.send("started"), stopped=lambda: _stopped(conn))
    conn.send(rates)


def _stopped(conn: Connection) -> None:
    conn.send("stopped")
    conn.recv()  # the server's figures are read while the tabs are still open


def load(
    app: CaslApp,
    clients: int,
    seconds: float,
    run_seconds: float,
    *,
    prefix: str = "bench-load",
    assist: bool = False,
    tabs_process: bool = False,
) -> dict[str, Any]:
    """``clients`` tabs driving circles (module docstring); ``assist``: each profile starts with
    12 scripted runs and drives with the *Safety assist* on (the filter in every step);
    ``tabs_process``: the tabs run in another process, as browsers would."""
    if assist:
        seed_profiles(app, clients, prefix)
    figures: dict[str, Any] = {}
    t0 = [0.0, 0]

    def started() -> None:
        app.tick_durations.clear()
        app.tick_lateness.clear()
        app.tick_cpu.clear()
        t0[:] = [time.perf_counter(), app.ticks]

    def stopped() -> None:
        figures["tick"] = {
            "rate_hz": (app.ticks - t0[1]) / (time.perf_counter() - t0[0]),
            **app.tick_stats(),
        }
        with app._lock:
            infos = [s.state.assist_info() for s in app.sessions.values()]
        figures["assisted_tabs"] = sum(1 for a in infos if a.on and a.ready)

    args = (f"ws://127.0.0.1:{app.port}", clients, seconds, run_seconds, prefix, assist)
    if tabs_process:
        ours, theirs = multiprocessing.Pipe()
        child = multiprocessing.get_context("spawn").Process(
            target=_tabs_process, args=(theirs, *args), daemon=True
        )
        child.start()
        assert ours.recv() == "started"
        started()
        assert ours.recv() == "stopped"
        stopped()
        ours.send("go on")
        rates = ours.recv()
        child.join(30)
    else:
        rates = drive_tabs(*args, started=started, stopped=stopped)
    runs = sum(len(app.store.open_profile(f"{prefix}-{i}").runs()) for i in range(clients))
    return {**figures, "pose_hz": rates, "runs_stored": runs, "fits": app.fits.fits}


def load_average() -> str:
    """The machine's 1-minute load average now (other work on it skews every figure here)."""
    return f"{os.getloadavg()[0]:.2f}"


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def print_load(name: str, clients: int, seconds: float, result: dict[str, Any]) -> None:
    tick, hz = result["tick"], result["pose_hz"]
    ok = tick["p95_ms"] <= 10.0 and tick["missed"] == 0
    print(
        f"{name}: {clients} tabs driving for {seconds:.0f} s "
        f"({result['assisted_tabs']} with the assist; load average {result['load']}): "
        f"tick p50 {tick['p50_ms']:.2f} ms, p95 {tick['p95_ms']:.2f} ms, max "
        f"{tick['max_ms']:.1f} ms, {tick['missed']:.0f} missed deadlines of {tick['ticks']:.0f} "
        f"(target p95 <= 10 ms and none missed: {verdict(ok)}); ticks start late by p95 "
        f"{tick['late_p95_ms']:.1f} ms; {tick['rate_hz']:.1f} ticks/s; the tick thread's own "
        f"CPU time p50 {tick['cpu_p50_ms']:.2f} ms, p95 {tick['cpu_p95_ms']:.2f} ms a tick"
    )
    print(
        f"  pose updates per tab while driving: min {min(hz):.1f} Hz, median "
        f"{statistics.median(hz):.1f} Hz (target >= 15 Hz: {verdict(min(hz) >= 15)}); "
        f"{result['runs_stored']} runs stored, {result['fits']} background refits so far"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--run-seconds", type=float, default=8.0)
    parser.add_argument("--ratings", type=int, default=6)
    parser.add_argument("--idle-seconds", type=float, default=3.0)
    parser.add_argument(
        "--assist", action="store_true", help="profiles with 12 runs, driven with the assist on"
    )
    parser.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the baseline (each tab ticked alone, as before the batched tick)",
    )
    parser.add_argument(
        "--tabs-process",
        action="store_true",
        help="run the simulated tabs in a process of their own (as browsers are)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    phases = [("batched", True)] if args.no_baseline else [("baseline", False), ("batched", True)]
    result: dict[str, Any] = {"load_start": load_average()}
    with tempfile.TemporaryDirectory() as tmp, CaslApp(port=0, db=Path(tmp) / "bench.db") as app:
        app.fits.wait_idle(5)
        time.sleep(3.0)  # let the solver process finish importing
        result["idle_tick"] = idle = idle_ticks(app, args.idle_seconds)
        result["refit_to_floor_s"] = latencies = refit_latency(app, args.ratings)
        for name, batch in phases:
            app.batch_ticks = batch
            app.fits.wait_idle(60)
            result[name] = load(
                app,
                args.clients,
                args.seconds,
                args.run_seconds,
                prefix=f"bench-{name}",
                assist=args.assist,
                tabs_process=args.tabs_process,
            )
            result[name]["load"] = load_average()
    if args.json:
        print(json.dumps(result, indent=1))
        return
    good = [x for x in latencies if x == x]
    print(f"load average at the start: {result['load_start']}")
    print(
        f"idle server for {args.idle_seconds:.0f} s: {idle['rate_hz']:.1f} ticks/s (target 50), "
        f"tick p95 {idle['p95_ms']:.2f} ms (target <= 10 ms), {idle['missed']:.0f} missed deadlines"
    )
    if good:
        print(
            f"refit to floor, 20-run profile ({len(latencies)} rating changes): median "
            f"{statistics.median(good):.2f} s, max {max(good):.2f} s  (target <= 1 s)"
        )
    for name, _ in phases:
        print_load(name, args.clients, args.seconds, result[name])


if __name__ == "__main__":
    main()
