"""One browser tab: its profile, world, chair, run being recorded, GUI and scene.

A :class:`Session` is made in ``on_client_connect`` and closed in ``on_client_disconnect``. Its
GUI lives in ``client.gui``, its scene in ``client.scene`` (:class:`app.scene.SceneView`). Three
kinds of threads touch it:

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

import functools
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import viser
from viser._messages import HotkeyKey

from app.drive import Direction, DriveInput
from app.profiles import RATINGS, ProfileHub, RunView, WorldView
from app.scene import (
    HALO_ASSIST,
    HALO_CORRECTING,
    HALO_CRASH,
    HALO_GOAL,
    HALO_IDLE,
    JOYSTICK_RADIUS,
    LAYER_LABELS,
    LAYERS,
    SceneView,
)
from app.text import md
from casl.demonstrations import Dataset
from casl.errors import CaslError, InvalidConfig, InvalidFile, ProfileNotFound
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
MAX_UPLOAD_BYTES = 20 * 2**20
DEFAULT_WORLD = "paper"
RESUME_KEY = "casl.resume"

# Keys: I/J/K/L (a "T" of keys under the right hand, like W/A/S/D for the left) because viser's
# camera already moves on W/A/S/D/Q/E and the arrows. U/O drive forward while turning: keyboards
# auto-repeat only the last key pressed, so I held with J would not combine. Space stops.
HOTKEYS: tuple[tuple[str, HotkeyKey, tuple[Direction, ...]], ...] = (
    ("Drive forward", "I", ("forward",)),
    ("Drive in reverse", "K", ("reverse",)),
    ("Turn left", "J", ("left",)),
    ("Turn right", "L", ("right",)),
    ("Forward and left", "U", ("forward", "left")),
    ("Forward and right", "O", ("forward", "right")),
)
STOP_HOTKEY: HotkeyKey = "space"


@dataclass(frozen=True)
class _EndedRun:
    """What is needed to store a run, captured when it ends (the tab may change world or close
    before the I/O thread gets to it)."""

    sim: Simulator
    reason: str
    hub: ProfileHub
    storage_session: int | None
    assist_steps: int
    corrected_steps: int
    steps: int
    start_index: int


def _fmt(x: float | None, unit: str = "", digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}{unit}"


class Session:
    """The state and UI of one tab (see the module docstring)."""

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
        self._hint_at = 0.0
        self._verdict_at = 0.0
        self._gui_main: list[Any] = []
        self._commands: list[Any] = []
        self._login: Any = None
        self._rate_choices: dict[str, int] = {}
        self._replay_choices: dict[str, int] = {}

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
            self._enter(hub, world_name, storage_session, resumed=True)
            return
        self._build_login()

    def _build_login(self) -> None:
        self.mode = "login"
        gui = self.gui
        world = World.load(DEFAULT_WORLD)  # something to look at while choosing a profile
        self.scene.draw_world(world)
        start = world.starts[0]
        self.scene.set_pose(start.x, start.y, start.heading)
        self._login = gui.add_folder("Profile", order=0)
        with self._login:
            gui.add_markdown(
                "Teach the wheelchair where **you** feel unsafe: open your profile "
                "(a new name creates one; a PIN is optional)."
            )
            self.gui_name = gui.add_text("Profile name", "", hint="letters, digits, spaces, _ . -")
            self.gui_pin: Any = gui.add_text("PIN", "", hint="optional: 4 to 64 characters")
            self.gui_open = gui.add_button("Open profile", color="blue")
            names = [p.name for p in self.app.store.list_profiles()][:30]
            listing = ", ".join(md(n) for n in names) if names else "none yet"
            self.gui_known = gui.add_markdown(f"Existing profiles: {listing}")
        self._on(self.gui_open, lambda _: self._open_clicked(), kind="on_click")

    def _open_clicked(self) -> None:
        with self._actions:  # a double click must not open the profile twice
            if self.hub is None and self.mode == "login":
                self._open(self.gui_name.value.strip(), self.gui_pin.value or None)

    def _open(self, name: str, pin: str | None) -> None:
        store = self.app.store
        created = False
        try:
            try:
                store.profile_info(name)
            except ProfileNotFound:
                store.create_profile(name, pin)
                created = True
            profile = store.open_profile(name, pin)
        except CaslError as exc:
            self.notify("Profile not opened", str(exc), error=True)
            return
        self.gui_pin.value = ""
        hub = self.app.hub_for(profile)
        self.token = self.app.new_token()
        self.client.local_storage.set_item(RESUME_KEY, self.token)
        if created:
            self.notify("Profile created", f"Welcome, {profile.name}.")
        self._enter(hub, DEFAULT_WORLD, None, resumed=False)

    def _enter(self, hub: ProfileHub, world_name: str, storage_session: int | None, *,
               resumed: bool) -> None:
        if self._login is not None:
            self._login.remove()
            self._login = None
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
            for handle in self._gui_main + self._commands:
                handle.remove()
            self._gui_main, self._commands = [], []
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

        drive = gui.add_folder("Drive", order=4)
        with drive:
            self.gui_start_pose: Any = gui.add_dropdown("Start pose", ["1"], initial_value="1")
            self.gui_start = gui.add_button("Start run", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.gui_stop = gui.add_button("Stop run", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.gui_discard = gui.add_button("Discard run", icon=viser.Icon.TRASH, disabled=True)
            self.gui_drive_status = gui.add_markdown("Press **Start run**, then drive.")
            self.gui_forward = gui.add_button("Forward", icon=viser.Icon.ARROW_UP, hint="hold; key I")
            self.gui_left = gui.add_button("Left", icon=viser.Icon.ARROW_LEFT, hint="hold; key J")
            self.gui_right = gui.add_button("Right", icon=viser.Icon.ARROW_RIGHT, hint="hold; key L")
            self.gui_reverse = gui.add_button("Reverse", icon=viser.Icon.ARROW_DOWN, hint="hold; key K")
            self.gui_speed = gui.add_slider("Top speed", 0.2, 1.0, 0.1, self.speed_fraction,
                                            hint="fraction of the chair's fastest speed")
            self.gui_assist = gui.add_checkbox("Safety assist", False,
                                               hint="filter every command through the learned h")
            self.gui_assist_status = gui.add_markdown("Safety assist: off")
            gui.add_markdown("Keys: **I** forward, **K** reverse, **J**/**L** turn, **U**/**O** "
                             "forward-left/right, **space** stop. Or drag the puck beside the floor.")
        rank = gui.add_folder("Rank", order=5)
        with rank:
            self.gui_rate_run: Any = gui.add_dropdown("Rate run", ["no successful run yet"])
            self.gui_rating = gui.add_button_group("Felt safety", [str(r) for r in RATINGS],
                                                   hint="1 = far too close for me, 5 = relaxed")
            self.gui_comfort: Any = gui.add_button_group(
                "Too close for me below", ["none", *[str(r) for r in RATINGS[1:]]],
                hint="runs rated below this felt too close (semisafe)")
            self.gui_runs = gui.add_markdown("No runs yet.")
        layers = gui.add_folder("Layers", order=6, expand_by_default=False)
        with layers:
            self.gui_layers = {layer: gui.add_checkbox(LAYER_LABELS[layer], True) for layer in LAYERS}
            self.gui_legend = gui.add_markdown(
                "Heat map: red h < 0 (unsafe), white h = 0, teal safe. Black line: h = 0. "
                "Blue lines: your levels (thick: too close for me). Runs: black failed, orange to "
                "blue by reward. Red dots: blamed failure samples; white: exonerated.")
        replay = gui.add_folder("Replay", order=7, expand_by_default=False)
        with replay:
            self.gui_replay_run: Any = gui.add_dropdown("Replay run", ["no run yet"])
            self.gui_replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY)
            self.gui_replay_stop = gui.add_button("Stop replay", icon=viser.Icon.PLAYER_STOP)
        files = gui.add_folder("Files", order=8, expand_by_default=False)
        with files:
            self.gui_download_data = gui.add_button("Download dataset", icon=viser.Icon.DOWNLOAD)
            self.gui_download_model = gui.add_button("Download model", icon=viser.Icon.DOWNLOAD)
            self.gui_upload = gui.add_upload_button("Upload dataset", icon=viser.Icon.UPLOAD,
                                                    mime_type="application/json")
            self.gui_examples = gui.add_button("Load example runs", icon=viser.Icon.WAND)
        self.gui_logout = gui.add_button("Switch profile", order=9, icon=viser.Icon.LOGOUT)
        self._gui_main = [*top, drive, rank, layers, replay, files, self.gui_logout]
        self._wire_main()

    def _on(self, handle: Any, action: Callable[[Any], None], *, kind: str = "on_update") -> None:
        """Run ``action(value)`` when the *user* changes ``handle``: viser also calls the
        callbacks when the server sets a value (``event.client`` is None then), which would loop."""

        def callback(event: Any) -> None:
            if event.client is None:
                return
            self._safely(lambda: action(event.target.value))

        getattr(handle, kind)(callback)

    def _wire_main(self) -> None:
        on = self._on
        on(self.gui_world, lambda _: self._world_changed())
        on(self.gui_start, lambda _: self.start_run(), kind="on_click")
        on(self.gui_stop, lambda _: self.stop_run("stopped"), kind="on_click")
        on(self.gui_discard, lambda _: self.discard_run(), kind="on_click")
        on(self.gui_start_pose, lambda _: self._start_pose_changed())
        on(self.gui_speed, lambda v: setattr(self, "speed_fraction", float(v)))
        on(self.gui_assist, lambda v: self.set_assist(bool(v)))
        on(self.gui_rating, self._rate_clicked, kind="on_click")
        on(self.gui_comfort, self._comfort_clicked, kind="on_click")
        for layer, box in self.gui_layers.items():
            on(box, functools.partial(self._layer_switched, layer))
        on(self.gui_replay, lambda _: self.start_replay(), kind="on_click")
        on(self.gui_replay_stop, lambda _: self.stop_replay(), kind="on_click")
        on(self.gui_download_data, lambda _: self.download_dataset(), kind="on_click")
        on(self.gui_download_model, lambda _: self.download_model(), kind="on_click")
        on(self.gui_upload, self.upload_dataset, kind="on_upload")
        on(self.gui_examples, lambda _: self.load_examples(), kind="on_click")
        on(self.gui_logout, lambda _: self._logout(), kind="on_click")

        pad: tuple[tuple[viser.GuiButtonHandle, Direction], ...] = (
            (self.gui_forward, "forward"), (self.gui_reverse, "reverse"),
            (self.gui_left, "left"), (self.gui_right, "right"))
        for button, direction in pad:
            self._wire_pad(button, direction)
        for label, key, directions in HOTKEYS:
            command = self.gui.add_command(label, hotkey=key)
            command.on_trigger(self._key_handler(directions))
            self._commands.append(command)
        stop = self.gui.add_command("Stop the chair", hotkey=STOP_HOTKEY)

        async def stop_now(_: object) -> None:
            self.drive.stop()

        stop.on_trigger(stop_now)
        self._commands.append(stop)

    def _layer_switched(self, layer: str, visible: object) -> None:
        self.scene.set_layer(layer, bool(visible))

    def _wire_pad(self, button: viser.GuiButtonHandle, direction: Direction) -> None:
        async def held(_: object) -> None:
            self.drive.hold(direction)
            self._hint_if_idle()

        async def released(_: object) -> None:
            self.drive.release(direction)

        button.on_hold(held, callback_hz=20.0)
        button.on_click(released)

    def _key_handler(self, directions: tuple[Direction, ...]) -> Callable[[object], Any]:
        async def pressed(_: object) -> None:
            self.drive.key(*directions)
            self._hint_if_idle()

        return pressed

    def _wire_joystick(self) -> None:
        stick = self.scene.joystick
        if stick is None:
            return

        async def dragged(event: Any) -> None:
            if event.phase == "end":
                self.drive.joystick_end()
                self.scene.set_knob(0.0, 0.0)
                return
            cx, cy, _ = stick.position
            dx = float(event.end_position[0]) - cx
            dy = float(event.end_position[1]) - cy
            reach = math.hypot(dx, dy)
            if reach > JOYSTICK_RADIUS:
                dx, dy = dx * JOYSTICK_RADIUS / reach, dy * JOYSTICK_RADIUS / reach
            self.drive.joystick(dy / JOYSTICK_RADIUS, -dx / JOYSTICK_RADIUS)
            self.scene.set_knob(dx, dy)
            self._hint_if_idle()

        stick.on_drag(dragged)

    def _hint_if_idle(self) -> None:
        """Driving while no run is recorded: say so (but leave a run's verdict up for a while)."""
        now = time.monotonic()
        if self.mode == "idle" and now - self._hint_at > 2.0 and now - self._verdict_at > 6.0:
            self._hint_at = now
            self.gui_drive_status.content = "Not recording: press **Start run** to drive."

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
            self.gui_start_pose.options = [str(i + 1) for i in range(len(world.starts))]
            self.gui_start_pose.value = "1"
            self.scene.draw_world(world)
            self._wire_joystick()
            self._place_at_start()
            if self.token:
                self.app.remember(self.token, self.hub, world.name, storage_session)
            view = self.hub.view(world.name)
            self._show_runs(view)
            self._show_model(view)
            self.hub.ensure_model(world)

    def _start_pose_changed(self) -> None:
        try:
            index = int(self.gui_start_pose.value) - 1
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
            self.drive.stop()
            self.scene.draw_trail(None)
            self.scene.draw_correction(None, None)
            self._place_at_start()
            self.gui_start.disabled = True
            self.gui_stop.disabled = False
            self.gui_discard.disabled = False
            self.gui_drive_status.content = "Recording: drive to the goal."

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
            self.app.io.submit(self._store_run, ended)

    def discard_run(self) -> None:
        with self._actions:
            with self._lock:
                if self.mode != "recording":
                    return
                self.mode = "idle"
            self.drive.stop()
            self.scene.draw_trail(None)
            self.scene.draw_correction(None, None)
            self._place_at_start()
            self._buttons_idle()
            self.gui_drive_status.content = "Run discarded: nothing stored."

    def _buttons_idle(self) -> None:
        self.gui_start.disabled = False
        self.gui_stop.disabled = True
        self.gui_discard.disabled = True

    def _ended(self, sim: Simulator, reason: str) -> _EndedRun:
        """Snapshot of the run that just ended (call with ``self._lock`` held)."""
        assert self.hub is not None
        return _EndedRun(sim, reason, self.hub, self.storage_session, self._assist_steps,
                         self._corrected_steps, self._steps, self.start_index)

    def _store_run(self, ended: _EndedRun) -> None:
        """On the I/O thread: store the run that just ended, then show what happened. A run that
        ended is stored even if its tab has closed meanwhile."""
        sim = ended.sim
        try:
            outcome = sim.outcome or ("timeout" if sim.done else ended.reason)
            states, controls = sim.trajectory()
            if len(states) < 2:
                self.gui_drive_status.content = "Nothing stored: the chair never moved."
                return
            stored = ended.hub.add_run(
                sim.world, states, controls, outcome=outcome, dt=sim.dt,
                clearance=max(sim.min_clearance, 0.0), session_id=ended.storage_session,
                assist=ended.assist_steps > 0, dynamics_params=sim.dynamics.params(),
                metadata={"assist_steps": ended.assist_steps, "corrected_steps": ended.corrected_steps,
                          "steps": ended.steps, "start": ended.start_index},
            )
            if self.mode == "closed" or self.world is None or self.world.name != sim.world.name:
                return
            view = ended.hub.view(sim.world.name)
            number = next((r.number for r in view.runs if r.id == stored.id), len(view.runs))
            verdict = {"collision": "failure (collision)", "goal": "success (goal reached)",
                       "timeout": "time limit reached", "stopped": "stopped by you"}.get(outcome, outcome)
            text = f"Run {number} stored: {verdict} after {sim.t:.1f} s."
            if not stored.failed:
                text += " How safe did it feel? Rate it under **Rank**."
                label = next((lab for lab, rid in self._rate_choices.items() if rid == stored.id), None)
                if label is not None:
                    self.gui_rate_run.value = label
            self._verdict_at = time.monotonic()
            self.gui_drive_status.content = text
        except CaslError as exc:
            self.notify("Run not stored", str(exc), error=True)
        except Exception as exc:
            log.exception("storing a run failed")
            self.notify("Run not stored", f"unexpected error: {exc}", error=True)
        finally:
            with self._lock:
                if self.mode == "saving":
                    self.mode = "idle"
            if self.mode != "closed":
                self._buttons_idle()

    # ==== ranking ========================================================================

    def _rate_clicked(self, value: str) -> None:
        assert self.hub is not None and self.world is not None
        run_id = self._rate_choices.get(str(self.gui_rate_run.value))
        if run_id is None:
            self.notify("Nothing to rate", "Finish a run at the goal first.", error=True)
            return
        self.hub.rate(self.world, run_id, int(value))

    def _comfort_clicked(self, value: str) -> None:
        assert self.hub is not None and self.world is not None
        self.hub.set_comfortable_from(self.world, 1 if value == "none" else int(value))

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
        assert self.hub is not None
        self._show_status(view)
        self.scene.draw_runs(view.runs)
        ratings, comfortable = self.hub.ratings()
        rows = ["| # | outcome | time | min clearance | assist | rating | reward |",
                "|---|---|---|---|---|---|---|"]
        for r in reversed(view.runs):
            outcome = "failed" if r.failed else (r.run.outcome or "success")
            rating = ratings.get(r.id)
            rows.append(f"| {r.number} | {md(outcome)} | {r.duration:.1f} s | "
                        f"{_fmt(r.run.clearance, ' m')} | {'on' if r.run.assist else 'off'} | "
                        f"{rating if rating is not None else '–'} | {r.reward:.2f} ({md(r.label)}) |")
        self.gui_runs.content = "\n".join(rows) if view.runs else "No runs yet."
        successes = [r for r in reversed(view.runs) if not r.failed]
        self._rate_choices = self._refill(
            self.gui_rate_run, self._rate_choices,
            {self._choice_label(r, ratings.get(r.id)): r.id for r in successes},
            "no successful run yet")
        self.gui_comfort.value = "none" if comfortable <= 1 else str(comfortable)
        self._replay_choices = self._refill(
            self.gui_replay_run, self._replay_choices,
            {f"Run {r.number} ({'failed' if r.failed else r.run.outcome})": r.id
             for r in reversed(view.runs)},
            "no run yet")

    @staticmethod
    def _refill(dropdown: Any, old: dict[str, int], new: dict[str, int], empty: str) -> dict[str, int]:
        """New options for a dropdown of runs, keeping the run that was selected (its label may
        have changed, e.g. from "not rated" to "rated 4")."""
        selected = old.get(str(dropdown.value))
        options = list(new) or [empty]
        keep = next((label for label, rid in new.items() if rid == selected), options[0])
        if tuple(options) != tuple(dropdown.options):
            dropdown.options = options
        if dropdown.value != keep:
            dropdown.value = keep
        return new

    @staticmethod
    def _choice_label(run: RunView, rating: int | None) -> str:
        felt = f", rated {rating}" if rating is not None else ", not rated"
        return f"Run {run.number} ({run.duration:.1f} s{felt})"

    def _show_model(self, view: WorldView) -> None:
        self._show_status(view)
        product = view.product
        self.scene.draw_model(product.drawing if product is not None else None)
        new_filter, note = None, "no model yet"
        if product is not None:
            try:
                new_filter = SafetyFilter(product.model, self.config.dynamics(), alpha=1.0)
                note = "ready"
            except CaslError as exc:
                note = f"unavailable: {exc}"
        with self._lock:
            self.filter = new_filter
            self.filter_note = note
        self._show_assist(None)

    # ==== assist =========================================================================

    def set_assist(self, on: bool) -> None:
        with self._lock:
            self.assist = on
        self._show_assist(None)

    def _show_assist(self, result: Any) -> None:
        with self._lock:
            on, note, filt = self.assist, self.filter_note, self.filter
            corrected, assisted = self._corrected_steps, self._assist_steps
        if not on:
            text = "Safety assist: off"
        elif filt is None:
            text = f"Safety assist: on, waiting ({md(note)})"
        elif result is None:
            text = "Safety assist: on"
        elif result.active:
            text = (f"Safety assist: **correcting** speed {result.u_nominal[0]:.2f} → "
                    f"{result.u[0]:.2f} m/s, turn {result.u_nominal[1]:.2f} → {result.u[1]:.2f} rad/s "
                    f"(h = {result.h:.2f})")
        else:
            text = f"Safety assist: on, not correcting (h = {result.h:.2f})"
        if on and assisted:
            text += f" · corrected {100 * corrected / assisted:.0f}% of this run"
        self.gui_assist_status.content = text

    def _show_correction(self, pose: np.ndarray | None, result: Any) -> None:
        """While the assist is on: the next 1.5 s under the asked and the applied command (the
        two paths coincide when it does not correct)."""
        if pose is None or result is None:
            self.scene.draw_correction(None, None)
            return
        dynamics = self.config.dynamics()
        t: Any = np.linspace(0.0, 1.5, 16)  # Unicycle.step takes one dt per row
        x = np.broadcast_to(pose, (len(t), 3))
        asked = dynamics.step(x, np.broadcast_to(result.u_nominal, (len(t), 2)), t)
        applied = dynamics.step(x, np.broadcast_to(result.u, (len(t), 2)), t)
        self.scene.draw_correction(asked, applied)

    # ==== replay =========================================================================

    def start_replay(self) -> None:
        assert self.hub is not None and self.world is not None
        run_id = self._replay_choices.get(str(self.gui_replay_run.value))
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
        self.gui_drive_status.content = f"Replaying run {run.number}."

    def stop_replay(self) -> None:
        with self._lock:
            if self.mode != "replay":
                return
            self.mode = "idle"
            self._replay_states = None
        self.scene.draw_trail(None)
        self._place_at_start()
        self.gui_drive_status.content = "Replay stopped."

    # ==== files ==========================================================================

    def download_dataset(self) -> None:
        assert self.hub is not None and self.world is not None
        dataset = self.hub.store.export_dataset(world=self.world.name)
        if not dataset.demonstrations:
            self.notify("Nothing to download", "This world has no runs yet.", error=True)
            return
        body = json.dumps(dataset.to_json_dict()).encode()
        self.client.send_file_download(self._filename("dataset"), body, save_immediately=True)

    def download_model(self) -> None:
        assert self.hub is not None and self.world is not None
        product = self.hub.view(self.world.name).product
        if product is None:
            self.notify("No model yet", "Record a run first; the model appears when it is fitted.",
                        error=True)
            return
        body = json.dumps(product.model.to_json_dict(), indent=1).encode()
        self.client.send_file_download(self._filename("model"), body, save_immediately=True)

    def _filename(self, kind: str) -> str:
        assert self.hub is not None and self.world is not None
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in self.hub.name)
        return f"casl-{safe}-{self.world.name}.{kind}.json"

    def upload_dataset(self, uploaded: Any) -> None:
        assert self.hub is not None and self.world is not None
        name = str(getattr(uploaded, "name", "upload"))[:200]
        content = getattr(uploaded, "content", b"")
        try:
            if len(content) > MAX_UPLOAD_BYTES:
                raise InvalidFile(f"the file has {len(content) / 2**20:.0f} MB; the limit is "
                                  f"{MAX_UPLOAD_BYTES / 2**20:.0f} MB")
            try:
                data = json.loads(content.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise InvalidFile(f"not a JSON file ({exc})") from None
            dataset = Dataset.from_json_dict(data)
            n = self.hub.import_dataset(self.world, dataset, source=name)
        except CaslError as exc:
            self.notify(f"Nothing imported from {name}", str(exc), error=True)
            return
        others = len(dataset.demonstrations) - n
        where = f" ({others} of them for other worlds)" if others else ""
        self.notify("Dataset imported", f"{len(dataset.demonstrations)} runs from {name}{where}.")

    def load_examples(self) -> None:
        assert self.hub is not None and self.world is not None
        from casl.drivers import scripted_dataset

        world = self.world
        self.gui_examples.disabled = True
        try:
            if self.hub.store.runs(world.name):
                raise InvalidConfig("example runs only fill a world with no runs; this one has some")
            dataset = scripted_dataset(world, n_runs=12, seed=0, config=self.config)
            n = self.hub.load_examples(world, dataset)
        except CaslError as exc:
            self.notify("No example runs loaded", str(exc), error=True)
            return
        finally:
            self.gui_examples.disabled = False
        self.notify("Example runs loaded", f"{n} runs of scripted drivers (careful to crashing).")

    # ==== the 50 Hz tick =================================================================

    def tick(self, k: int) -> None:
        """One simulation step (called by the app's tick thread; never blocks on I/O).

        The 5 Hz extras (trail, readouts) are staggered by tab, so that eight tabs do not all
        redraw their trails on the same tick."""
        k += self.id
        finished: Simulator | None = None
        ended: _EndedRun | None = None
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
                self.gui_drive_status.content = (
                    f"Recording: {sim_now.t:.1f} s, clearance {max(sim_now.clearance, 0.0):.2f} m")
            if self.assist:
                self._show_assist(self._last_filter)
                self._show_correction(pose, self._last_filter)
        if ended is not None:
            self.drive.stop()
            self.scene.draw_correction(None, None)
            self.app.io.submit(self._store_run, ended)
        if mode == "replay" and self.mode == "idle":
            self.gui_drive_status.content = f"Replay of run {self._replay_number} finished."

    # ==== teardown and helpers ===========================================================

    def _stop_everything(self) -> None:
        with self._lock:
            if self.mode in ("recording", "replay"):
                self.mode = "idle"
            self._replay_states = None
        self.drive.stop()
        self.scene.draw_trail(None)
        self.scene.draw_correction(None, None)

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
