"""The CASL web app: a viser server, one :class:`app.session.Session` per tab, a 50 Hz tick.

:class:`CaslApp` owns the SQLite :class:`casl.storage.Store`, the open profiles
(:class:`app.profiles.ProfileHub`, shared by the tabs of one profile), the sessions (a dict under
a lock, filled in ``on_client_connect`` and emptied in ``on_client_disconnect``), the background
refits (:class:`app.fitting.FitService`), one I/O thread for storing finished runs, and the tick
thread that steps every tab's chair at a fixed 50 Hz, all driving chairs in one vectorised step
(:func:`app.ticks.run_tick`). :func:`main` is what ``casl serve`` and
``python -m app`` run.

A reload of the page is a new viser client: the tab keeps a random token in the browser's
``localStorage`` and the app maps it (in memory, for ``RESUME_SECONDS``) to the profile, world
and storage session, so the reloaded tab comes back to them without asking for the PIN again.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import viser

from app.binding import check_bindable
from app.fitting import FitService
from app.profiles import ProfileHub
from app.session import DT, Session
from app.ticks import run_tick
from app.tokens import ResumeTokens
from app.verifying import VerifyService
from app.viser_compat import refuse_share_tunnel
from casl.assessment.verification import VerifyConfig
from casl.core.errors import CaslError, InvalidConfig
from casl.storage import ProfileStore, Store

log = logging.getLogger(__name__)

LOOPBACK = frozenset({"127.0.0.1", "localhost", "::1"})
IDLE_SESSION_SECONDS = 15 * 60.0  # end a storage session this long after its last tab closed
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # main() stops cleanly on either


class CaslApp:
    """The running app (see the module docstring). ``port=0`` picks a free port."""

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        db: str | Path | None = None,
        fit_processes: bool = True,
        debounce: float = 0.25,
        verbose: bool = False,
        verify_config: VerifyConfig | None = None,
        batch_ticks: bool = True,
    ):
        check_bindable(host, port)  # before anything starts: viser would hang or move port
        self.store = Store(db)
        # Served beyond loopback, the login lists no profile names and new profiles need a PIN.
        self.shared = host not in LOOPBACK
        self.fits = FitService(debounce=debounce, processes=fit_processes)
        self.verifier = VerifyService(processes=fit_processes, config=verify_config)
        self.io = ThreadPoolExecutor(max_workers=1, thread_name_prefix="casl-io")
        self._lock = threading.Lock()
        self.sessions: dict[int, Session] = {}
        self._hubs: dict[int, ProfileHub] = {}
        self.tokens = ResumeTokens()
        self.tick_durations: deque[float] = deque(maxlen=30_000)  # [s] work per tick
        self.tick_lateness: deque[float] = deque(maxlen=30_000)  # [s] start after schedule
        # [s] the tick thread's own CPU time per tick: its work without the waits for the GIL
        # and for a core (on a loaded machine the wall-clock durations above measure those too)
        self.tick_cpu: deque[float] = deque(maxlen=30_000)
        self.ticks = 0
        # False: each tab ticked alone, as before the batched tick (bench/app_load.py's baseline)
        self.batch_ticks = batch_ticks
        self._stop = threading.Event()
        # The driving loop should not wait 5 ms for the GIL behind a callback thread.
        sys.setswitchinterval(0.001)
        self.server = viser.ViserServer(host=host, port=port, label="CASL", verbose=verbose)
        if port and self.server.get_port() != port:  # taken since the check: refuse, as it does
            taken = self.server.get_port()
            self.server.stop()
            self.fits.close()
            self.verifier.close()
            self.io.shutdown()
            self.store.close()
            raise InvalidConfig(f"--port {port}: already in use (viser moved to {taken})")
        self._lock_down()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._tick_thread = threading.Thread(target=self._tick_loop, name="casl-tick", daemon=True)
        self._tick_thread.start()
        self.fits.warm_up()

    # -- server ---------------------------------------------------------------------------

    def _lock_down(self) -> None:
        """No share button, and no share tunnel even if a client asks for one anyway."""
        self.server.gui.configure_theme(
            show_share_button=False,
            show_logo=False,
            control_width="large",
            brand_color=(34, 130, 118),
        )
        refuse_share_tunnel(self.server)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return http_url(self.server.get_host(), self.port)

    def _connect(self, client: viser.ClientHandle) -> None:
        session = Session(self, client)
        with self._lock:
            self.sessions[client.client_id] = session
        try:
            session.start()
        except Exception:
            log.exception("building tab %s failed", client.client_id)
            session.notify(
                "The app could not start this tab", "Reload the page to try again.", error=True
            )

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            session.close()
            if session.token:
                self.touch(session.token)

    # -- profiles and tokens --------------------------------------------------------------

    def hub_for(self, profile: ProfileStore) -> ProfileHub:
        with self._lock:
            hub = self._hubs.get(profile.id)
            if hub is None:
                hub = self._hubs[profile.id] = ProfileHub(profile, self.fits)
            return hub

    def new_token(self) -> str:
        return self.tokens.new()

    def remember(
        self, token: str, hub: ProfileHub, world: str, storage_session: int | None
    ) -> None:
        self.tokens.remember(token, hub.id, world, storage_session)

    def touch(self, token: str) -> None:
        self.tokens.touch(token)

    def resume(self, token: str) -> tuple[ProfileHub, str, int | None] | None:
        """The profile, world and storage session a token stands for, if it is still valid."""
        entry = self.tokens.valid(token)
        if entry is None:
            return None
        with self._lock:
            hub = self._hubs.get(entry.profile_id)
        return None if hub is None else (hub, entry.world, entry.storage_session)

    def leave_note(self, token: str, note: str) -> None:
        """Tell the tab that comes back with ``token`` (e.g. of a discarded run): now, if it is
        already back (a reload connects before the old tab disconnects), else when it resumes."""
        with self._lock:
            back = [s for s in self.sessions.values() if s.token == token]
        if not back:
            self.tokens.leave_note(token, note)
        for session in back:
            session.notify("While you were away", note, keep=True)

    def take_note(self, token: str) -> str | None:
        return self.tokens.take_note(token)

    def forget(self, token: str) -> None:
        self.tokens.forget(token)

    def _janitor(self) -> None:
        """End the storage sessions no tab has used for a while; drop stale tokens."""
        with self._lock:
            live = {s.token for s in self.sessions.values() if s.token}
            hubs = dict(self._hubs)
        for entry in self.tokens.sweep(live, IDLE_SESSION_SECONDS):
            hub = hubs.get(entry.profile_id)
            if hub is not None and entry.storage_session is not None:
                try:
                    hub.store.end_session(entry.storage_session)
                except CaslError:
                    pass
                entry.storage_session = None

    # -- the tick -------------------------------------------------------------------------

    def _tick_loop(self) -> None:
        next_at = time.perf_counter()
        k = 0
        while not self._stop.is_set():
            now = time.perf_counter()
            if now < next_at:
                time.sleep(next_at - now)
                now = time.perf_counter()
            self.tick_lateness.append(now - next_at)
            cpu = time.thread_time()
            with self._lock:
                sessions = list(self.sessions.values())
            if self.batch_ticks:
                run_tick(sessions, k)
            else:  # the reference: each tab alone, its chair's own step, its own wake
                for session in sessions:
                    run_tick([session], k, batch=False)
            self.tick_durations.append(time.perf_counter() - now)
            self.tick_cpu.append(time.thread_time() - cpu)
            self.ticks += 1
            k += 1
            if k % 500 == 0:  # every 10 s
                self.io.submit(self._janitor)
            next_at += DT
            if time.perf_counter() - next_at > 0.25:  # fell far behind (a stall): do not race
                next_at = time.perf_counter()

    def tick_stats(self) -> dict[str, float]:
        """Tick work and lateness percentiles [ms] over the last ``maxlen`` ticks, and ``missed``:
        how many of them started more than one period (``DT``) after their scheduled time;
        ``cpu_*``: the tick thread's own CPU time per tick (:attr:`tick_cpu`)."""
        d = np.array(self.tick_durations) * 1e3
        late = np.array(self.tick_lateness)[: d.size] * 1e3
        cpu = np.array(getattr(self, "tick_cpu", ()))[: d.size] * 1e3
        if d.size == 0:
            return {"ticks": 0}
        return {
            **(
                {"cpu_p50_ms": float(np.median(cpu)), "cpu_p95_ms": float(np.percentile(cpu, 95))}
                if cpu.size
                else {}
            ),
            "ticks": float(d.size),
            "missed": float(np.sum(late > DT * 1e3)),
            "p50_ms": float(np.percentile(d, 50)),
            "p95_ms": float(np.percentile(d, 95)),
            "max_ms": float(d.max()),
            "late_p95_ms": float(np.percentile(late, 95)),
        }

    # -- shutdown -------------------------------------------------------------------------

    def close(self) -> None:
        self._stop.set()
        self._tick_thread.join(timeout=2.0)
        with self._lock:
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for s in sessions:
            s.close()
        self.server.stop()
        self.fits.close()
        self.verifier.close()
        self.io.shutdown(wait=True, cancel_futures=False)
        self.store.close()

    def __enter__(self) -> CaslApp:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def http_url(host: str, port: int) -> str:
    """The address to open: an IPv6 host in brackets (``http://[::1]:8080``), as URLs need."""
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def main(host: str = "127.0.0.1", port: int = 8080, db: str | Path | None = None) -> None:
    """Serve the app until Ctrl-C or SIGTERM (``casl serve`` and ``python -m app``), then stop
    cleanly: the tabs, the server, the solver process and the database are closed in order."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)  # one line per connection otherwise
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
    try:
        app = CaslApp(host=host, port=port, db=db)
        try:
            print(
                f"CASL is running at {app.url}  (database {app.store.path}; Ctrl-C stops it)",
                flush=True,
            )
            while not stop.wait(0.5):
                pass
            print("CASL is stopping", flush=True)
        finally:
            app.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


__all__ = ["CaslApp", "http_url", "main"]
