"""One browser tab: its profile, world, chair, run being recorded, GUI and scene.

A :class:`Session` is made in ``on_client_connect`` and closed in ``on_client_disconnect``. Its
GUI lives in ``client.gui``, built by the panels of :mod:`app.panels` that it owns (login, drive,
rank, layers, replay, files); its scene in ``client.scene`` (:class:`app.scene.SceneView`). The
session keeps the state machine (login, idle, recording, saving, replay, closed) and what the tick
reads; the panels keep their GUI handles. Three kinds of threads touch it:

* viser's callback threads (buttons, uploads) and event loop (drive input, as ``async``
  callbacks so that a release is never handled before the hold that preceded it);
* the app's 50 Hz tick thread, which calls :meth:`tick` to step the chair;
* the app's I/O thread (storing a finished run) and the fit thread (a new model arrives through
  :meth:`profile_changed`).

``self._lock`` guards what the tick reads and writes (mode, simulator, filter, assist); it is
never held while storage or viser is called. User actions that change the mode take
``self._actions`` so that two clicks cannot interleave.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import viser

from app.drive import DriveInput
from app.panels.drive import HOTKEYS, DrivePanel
from app.panels.files import FilesPanel
from app.panels.layers import LayersPanel
from app.panels.login import DEFAULT_WORLD, RESUME_KEY, LoginPanel
from app.panels.rank import RankPanel
from app.panels.replay import ReplayPanel
from app.profiles import ProfileHub, WorldView
from app.runs import EndedRun, store_run
from app.scene import HALO_ASSIST, HALO_CORRECTING, HALO_CRASH, HALO_GOAL, HALO_IDLE, SceneView
from app.text import md
from casl.errors import CaslError
from casl.filter import SafetyFilter
from casl.sim import Simulator, WheelchairConfig
from casl.world import World, list_worlds

if TYPE_CHECKING:
    from app.server import CaslApp

log = logging.getLogger(__name__)

Mode = Literal["login", "idle", "recording", "saving", "replay", "closed"]

DT = 0.02  # [s] simulation step: 50 Hz
RUN_TIME_LIMIT = 180.0  # [s] of simulated time; the run ends as "timeout"
POSE_EVERY = 2  # ticks between pose messages: 25 Hz
TRAIL_EVERY = 10  # ticks between trail and readout updates: 5 Hz
TURN_FRACTION = 0.8  # of the chair's fastest turn, at full deflection


class Session:
    """The state of one tab, and the panels of its UI (see the module docstring)."""

    def __init__(self, app: CaslApp, client: viser.ClientHandle):
        self.app = app
        self.client = client
        self.id = client.client_id
        self.gui = client.gui
        self._lock = threading.Lock()
        self._actions = threading.RLock()
        self.drive = DriveInput()
        self.scene = SceneView(client, radius=WheelchairConfig().radius,
                               lookahead=WheelchairConfig().lookahead)
        self.mode: Mode = "login"
        self.hub: ProfileHub | None = None
        self.world: World | None = None
        self.config = WheelchairConfig()
        self.sim: Simulator | None = None
        self.filter: SafetyFilter | None = None
        self.filter_note = "no model yet"
        self.assist = False
        self.speed_fraction = 0.6
        self.storage_session: int | None = None
        self.token: str | None = None
        self.start_index = 0
        # the run being recorded
        self._assist_steps = 0
        self._corrected_steps = 0
        self._steps = 0
        self._last_filter: Any = None
        # replay
        self._replay_states: np.ndarray | None = None
        self._replay_index = 0.0
        self._replay_step = 1.0
        self._replay_number = 0
        # bookkeeping for the load benchmark and tests
        self.poses_sent = 0
        # the panels: the login screen, then (once a profile is open) the main screen
        self.login = LoginPanel(self)
        self.drive_panel: DrivePanel | None = None
        self.rank_panel: RankPanel | None = None
        self.layers_panel: LayersPanel | None = None
        self.replay_panel: ReplayPanel | None = None
        self.files_panel: FilesPanel | None = None
        self._gui_main: list[Any] = []

    @property
    def _rate_choices(self) -> dict[str, int]:
        """The runs offered in *Rate run*, by label (empty before a profile is open)."""
        return self.rank_panel.choices if self.rank_panel is not None else {}

    @property
    def _replay_choices(self) -> dict[str, int]:
        """The runs offered in *Replay run*, by label (empty before a profile is open)."""
        return self.replay_panel.choices if self.replay_panel is not None else {}

    # ==== login ==========================================================================

    def start(self) -> None:
        """Build the first screen: resume the tab's last profile, or ask for one."""
        token = None
        try:
            token = self.client.local_storage.get_item(RESUME_KEY, timeout=3.0)
        except (RuntimeError, TimeoutError):
            token = None
        resume = self.app.resume(token) if token else None
        if resume is not None:
            hub, world_name, storage_session = resume
            self.token = token
            self.enter(hub, world_name, storage_session, resumed=True)
            return
        self._build_login()

    def _build_login(self) -> None:
        self.mode = "login"
        self.login.build()

    def enter(self, hub: ProfileHub, world_name: str, storage_session: int | None, *,
              resumed: bool) -> None:
        """Open ``hub``'s profile in this tab: the main screen, on ``world_name``."""
        self.login.remove()
        self.hub = hub
        self._build_main()
        hub.subscribe(self.id, self)
        if world_name not in list_worlds():
            world_name = DEFAULT_WORLD
        self._set_world(world_name, storage_session)
        if resumed:
            self.notify("Welcome back", f"Profile {hub.name}, world {world_name}.")

    def _logout(self) -> None:
        with self._actions:
            self._stop_everything()
            if self.hub is not None:
                self.hub.unsubscribe(self.id)
                self._end_storage_session()
            if self.token:
                self.app.forget(self.token)
                self.client.local_storage.remove_item(RESUME_KEY)
            self.token = None
            self.hub = None
            for handle in self._gui_main:
                handle.remove()
            if self.drive_panel is not None:
                self.drive_panel.remove_commands()
            self._gui_main = []
            self.scene.chair.visible = False
            self._build_login()

    # ==== the main screen ================================================================

    def _build_main(self) -> None:
        gui = self.gui
        assert self.hub is not None
        top: list[Any] = []
        top.append(gui.add_markdown(f"**Profile:** {md(self.hub.name)}", order=1))
        self.gui_world: Any = gui.add_dropdown("World", list_worlds(), initial_value=DEFAULT_WORLD, order=2)
        top.append(self.gui_world)
        self.gui_status = gui.add_markdown("Runs: 0", order=3)
        top.append(self.gui_status)
        self.drive_panel = DrivePanel(self)
        self.rank_panel = RankPanel(self)
        self.layers_panel = LayersPanel(self)
        self.replay_panel = ReplayPanel(self)
        self.files_panel = FilesPanel(self)
        self.gui_logout = gui.add_button("Switch profile", order=9, icon=viser.Icon.LOGOUT)
        self._gui_main = [*top, self.drive_panel.folder, self.rank_panel.folder, self.layers_panel.folder,
                          self.replay_panel.folder, self.files_panel.folder, self.gui_logout]
        self.on_user(self.gui_world, lambda _: self._world_changed())
        for panel in (self.drive_panel, self.rank_panel, self.layers_panel, self.replay_panel,
                      self.files_panel):
            panel.wire()
        self.on_user(self.gui_logout, lambda _: self._logout(), kind="on_click")

    @property
    def drive_ui(self) -> DrivePanel:
        """The *Drive* panel (there is one once a profile has been opened)."""
        assert self.drive_panel is not None
        return self.drive_panel

    def on_user(self, handle: Any, action: Callable[[Any], None], *, kind: str = "on_update") -> None:
        """Run ``action(value)`` when the *user* changes ``handle``: viser also calls the
        callbacks when the server sets a value (``event.client`` is None then), which would loop."""

        def callback(event: Any) -> None:
            if event.client is None:
                return
            self._safely(lambda: action(event.target.value))

        getattr(handle, kind)(callback)

    # ==== worlds =========================================================================

    def _world_changed(self) -> None:
        name = str(self.gui_world.value)
        if self.world is not None and name == self.world.name:
            return
        self._set_world(name, None)

    def _set_world(self, name: str, storage_session: int | None) -> None:
        assert self.hub is not None
        with self._actions:
            world = World.load(name)
            self._stop_everything()
            if storage_session is None or self.world is not None:
                self._end_storage_session()
                storage_session = self.hub.store.start_session(world.name)
            self.storage_session = storage_session
            with self._lock:
                self.world = world
                self.start_index = 0
                self.sim = Simulator(world, self.config, dt=DT, time_limit=RUN_TIME_LIMIT)
                self.filter = None
                self.filter_note = "no model yet"
                self.mode = "idle"
            if self.gui_world.value != name:
                self.gui_world.value = name
            self.drive_ui.show_start_poses(len(world.starts))
            self.scene.draw_world(world)
            self.drive_ui.wire_joystick()
            self._place_at_start()
            if self.token:
                self.app.remember(self.token, self.hub, world.name, storage_session)
            view = self.hub.view(world.name)
            self._show_runs(view)
            self._show_model(view)
            self.hub.ensure_model(world)

    def start_pose_changed(self) -> None:
        try:
            index = int(self.drive_ui.gui_start_pose.value) - 1
        except ValueError:
            return
        with self._lock:
            if self.world is None or not 0 <= index < len(self.world.starts):
                return
            self.start_index = index
            idle = self.mode == "idle"
        if idle:
            self._place_at_start()

    def _place_at_start(self) -> None:
        with self._lock:
            if self.world is None:
                return
            start = self.world.starts[self.start_index]
        self.scene.set_pose(start.x, start.y, start.heading)
        self.scene.set_halo(HALO_IDLE)

    def _end_storage_session(self) -> None:
        if self.hub is not None and self.storage_session is not None:
            try:
                self.hub.store.end_session(self.storage_session)
            except CaslError:
                log.warning("could not end storage session %s", self.storage_session)
        self.storage_session = None

    # ==== runs ===========================================================================

    def _clear_floor(self) -> None:
        """Stop the chair and wipe the trail and the assist's paths."""
        self.drive.stop()
        self.scene.draw_trail(None)
        self.scene.draw_correction(None, None)

    def start_run(self) -> None:
        with self._actions:
            with self._lock:
                if self.world is None:
                    return
                if self.mode == "recording":
                    busy = "a run is being recorded: stop or discard it first"
                elif self.mode == "saving":
                    busy = "the last run is still being stored; try again in a moment"
                else:
                    busy = None
                if busy is None:
                    self._replay_states = None
                    sim = Simulator(self.world, self.config, dt=DT, time_limit=RUN_TIME_LIMIT)
                    sim.reset(self.start_index)
                    self.sim = sim
                    self._steps = self._assist_steps = self._corrected_steps = 0
                    self._last_filter = None
                    self.mode = "recording"
            if busy is not None:
                self.notify("Run not started", busy, error=True)
                return
            self._clear_floor()
            self._place_at_start()
            self.drive_ui.buttons_recording()
            self.drive_ui.say("Recording: drive to the goal.")

    def stop_run(self, reason: str = "stopped") -> None:
        """End the run now and store it (``reason`` is its outcome)."""
        with self._actions:
            with self._lock:
                if self.mode != "recording" or self.sim is None:
                    return
                self.mode = "saving"
                ended = self._ended(self.sim, reason)
            self.drive.stop()
            self.scene.draw_correction(None, None)
            self.app.io.submit(store_run, self, ended)

    def discard_run(self) -> None:
        with self._actions:
            with self._lock:
                if self.mode != "recording":
                    return
                self.mode = "idle"
            self._clear_floor()
            self._place_at_start()
            self.drive_ui.buttons_idle()
            self.drive_ui.say("Run discarded: nothing stored.")

    def _ended(self, sim: Simulator, reason: str) -> EndedRun:
        """Snapshot of the run that just ended (call with ``self._lock`` held)."""
        assert self.hub is not None
        return EndedRun(sim, reason, self.hub, self.storage_session, self._assist_steps,
                         self._corrected_steps, self._steps, self.start_index)

    # ==== what the hub tells us ==========================================================

    def profile_changed(self, world: str, what: str) -> None:
        if self.mode == "closed" or self.world is None or world != self.world.name or self.hub is None:
            return
        view = self.hub.view(world)
        if what == "runs":
            self._show_runs(view)
        elif what == "model":
            self._show_model(view)
        else:
            self._show_status(view)

    def _show_status(self, view: WorldView) -> None:
        failed = view.n_failed
        fitting = " · **fitting…**" if view.fitting else ""
        latency = f" · shown {view.last_latency:.2f} s after the change" if view.last_latency else ""
        self.gui_status.content = (
            f"Runs: {len(view.runs)} ({failed} failed, {len(view.runs) - failed} successful) · "
            f"model: {md(view.status)}{latency}{fitting}"
        )

    def _show_runs(self, view: WorldView) -> None:
        assert self.hub is not None and self.rank_panel is not None and self.replay_panel is not None
        self._show_status(view)
        self.scene.draw_runs(view.runs)
        ratings, comfortable = self.hub.ratings()
        self.rank_panel.show(view, ratings, comfortable)
        self.replay_panel.show(view)

    def _show_model(self, view: WorldView) -> None:
        self._show_status(view)
        product = view.product
        self.scene.draw_model(product.drawing if product is not None else None)
        new_filter, note = None, "no model yet"
        if product is not None:
            try:
                new_filter = SafetyFilter(product.model, self.config.dynamics())  # the one assist: FilterConfig's
                note = "ready"
            except CaslError as exc:
                note = f"unavailable: {exc}"
        with self._lock:
            self.filter = new_filter
            self.filter_note = note
        self.drive_ui.show_assist(None)

    def set_assist(self, on: bool) -> None:
        with self._lock:
            self.assist = on
        self.drive_ui.show_assist(None)

    # ==== replay =========================================================================

    def start_replay(self) -> None:
        assert self.hub is not None and self.world is not None and self.replay_panel is not None
        run_id = self.replay_panel.selected()
        if run_id is None:
            self.notify("Nothing to replay", "Record a run first.", error=True)
            return
        run = self.hub.run_view(self.world.name, run_id)
        if run is None:
            return
        with self._lock:
            if self.mode in ("recording", "saving"):
                self.notify("Replay not started", "finish the run being recorded first", error=True)
                return
            self._replay_states = run.states
            self._replay_index = 0.0
            self._replay_step = DT / run.run.dt
            self._replay_number = run.number
            self.mode = "replay"
        self.drive_ui.say(f"Replaying run {run.number}.")

    def stop_replay(self) -> None:
        with self._lock:
            if self.mode != "replay":
                return
            self.mode = "idle"
            self._replay_states = None
        self.scene.draw_trail(None)
        self._place_at_start()
        self.drive_ui.say("Replay stopped.")

    # ==== the 50 Hz tick =================================================================

    def tick(self, k: int) -> None:
        """One simulation step (called by the app's tick thread; never blocks on I/O).

        The 5 Hz extras (trail, readouts) are staggered by tab, so that eight tabs do not all
        redraw their trails on the same tick."""
        k += self.id
        finished: Simulator | None = None
        ended: EndedRun | None = None
        pose: np.ndarray | None = None
        trail: np.ndarray | None = None
        result = None
        halo = None
        with self._lock:
            mode = self.mode
            if mode == "recording" and self.sim is not None:
                sim = self.sim
                speed, turn = self.drive.command()
                cfg = self.config
                v = speed * self.speed_fraction * (cfg.v_max if speed >= 0 else -cfg.v_min)
                w = turn * TURN_FRACTION * (cfg.omega_max if turn >= 0 else -cfg.omega_min)
                u = np.array([v, w])
                halo = HALO_IDLE
                if self.assist and self.filter is not None:
                    lo, hi = sim.input_bounds()
                    result = self.filter.filter(sim.state, u, u_min=lo, u_max=hi)
                    u = result.u
                    self._assist_steps += 1
                    self._corrected_steps += bool(result.active)
                    self._last_filter = result
                    halo = HALO_CORRECTING if result.active else HALO_ASSIST
                step = sim.step(u)
                self._steps += 1
                pose = step.state
                if step.done:
                    self.mode = "saving"
                    finished = sim
                    ended = self._ended(sim, "stopped")
                    halo = HALO_CRASH if step.collided else HALO_GOAL
                if k % TRAIL_EVERY == 0 or finished is not None:
                    trail = sim.trajectory()[0]
            elif mode == "replay" and self._replay_states is not None:
                states = self._replay_states
                index = int(self._replay_index)
                if index >= len(states):
                    self.mode = "idle"
                    pose = states[-1]
                    self._replay_states = None
                else:
                    pose = states[index]
                    self._replay_index += self._replay_step
                    if k % TRAIL_EVERY == 0:
                        trail = states[: index + 1]
                halo = HALO_ASSIST
            else:
                return
        if pose is not None and (k % POSE_EVERY == 0 or finished is not None):
            if self.scene.set_pose(float(pose[0]), float(pose[1]), float(pose[2])):
                self.poses_sent += 1
        if halo is not None:
            self.scene.set_halo(halo)
        if trail is not None:
            self.scene.draw_trail(trail, (130, 130, 230) if mode == "replay" else (245, 140, 20))
        if mode == "recording" and (k % TRAIL_EVERY == 0 or finished is not None):
            sim_now = finished or self.sim
            if sim_now is not None and finished is None:
                self.drive_ui.say(
                    f"Recording: {sim_now.t:.1f} s, clearance {max(sim_now.clearance, 0.0):.2f} m")
            if self.assist:
                self.drive_ui.show_assist(self._last_filter)
                self.drive_ui.show_correction(pose, self._last_filter)
        if ended is not None:
            self.drive.stop()
            self.scene.draw_correction(None, None)
            self.app.io.submit(store_run, self, ended)
        if mode == "replay" and self.mode == "idle":
            self.drive_ui.say(f"Replay of run {self._replay_number} finished.")

    # ==== teardown and helpers ===========================================================

    def _stop_everything(self) -> None:
        with self._lock:
            if self.mode in ("recording", "replay"):
                self.mode = "idle"
            self._replay_states = None
        self._clear_floor()

    def close(self) -> None:
        """The tab is gone: stop driving, drop the subscription (a run in progress is discarded)."""
        with self._lock:
            self.mode = "closed"
            self._replay_states = None
        self.drive.stop()
        if self.hub is not None:
            self.hub.unsubscribe(self.id)

    def notify(self, title: str, body: str, *, error: bool = False) -> None:
        """A notification (rendered as plain text by viser: no escaping needed, none done)."""
        try:
            self.client.add_notification(title, body, auto_close_seconds=None if error else 6.0,
                                         color="red" if error else None, with_close_button=True)
        except Exception:  # the tab may be gone
            log.debug("notification to a closed tab dropped")

    def _safely(self, action: Callable[[], None]) -> None:
        """Run a user action; library errors become a message, bugs are logged and reported."""
        if self.mode == "closed":
            return
        try:
            action()
        except CaslError as exc:
            self.notify("That did not work", str(exc), error=True)
        except Exception as exc:
            log.exception("action failed in tab %s", self.id)
            self.notify("Something went wrong", f"{type(exc).__name__}: {exc}", error=True)


__all__ = ["DT", "HOTKEYS", "Session"]
