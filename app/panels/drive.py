"""The *Drive* folder and the drive input: run buttons, pad, keys, the puck, top speed and the
*Safety assist* switch with its readout."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from app.drive import Direction
from app.readout import ExecutedStep, assist_readout
from app.runs import StoredVerdict
from app.scene import JOYSTICK_RADIUS
from app.tabstate import Mode
from app.viser_compat import HotkeyKey
from casl.core.dynamics import ControlAffine
from casl.data.world import Pose
from casl.filter import FilterConfig

if TYPE_CHECKING:
    from app.panels.tab import Tab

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
# One line, like "Recording: 4.0 s, clearance 0.83 m": a status that changes height would move
# the pad buttons from under a held mouse button (the clock starts with the first command).
WAITING = "Recording: waiting for your first command"
SUGGESTED_START = "ghost chair"  # the Start pose box's entry for the start Start from here chose


class DrivePanel:
    def __init__(self, session: Tab):
        self.session = session
        gui = session.gui
        self._hint_at = 0.0
        self._verdict_at = 0.0
        self._commands: list[Any] = []
        self._starts = 1  # how many start poses the world has
        self.folder: Any = gui.add_folder("Drive", order=4)
        with self.folder:
            self.gui_start_pose: Any = gui.add_dropdown("Start pose", ["1"], initial_value="1")
            self.gui_start = gui.add_button("Start run", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.gui_stop = gui.add_button("Stop run", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.gui_discard = gui.add_button("Discard run", icon=viser.Icon.TRASH, disabled=True)
            self.gui_drive_status = gui.add_markdown("Press **Start run**, then drive.")
            self.gui_forward = gui.add_button(
                "Forward", icon=viser.Icon.ARROW_UP, hint="hold; key I"
            )
            self.gui_left = gui.add_button("Left", icon=viser.Icon.ARROW_LEFT, hint="hold; key J")
            self.gui_right = gui.add_button(
                "Right", icon=viser.Icon.ARROW_RIGHT, hint="hold; key L"
            )
            self.gui_reverse = gui.add_button(
                "Reverse", icon=viser.Icon.ARROW_DOWN, hint="hold; key K"
            )
            self.gui_speed = gui.add_slider(
                "Top speed",
                0.2,
                1.0,
                0.1,
                session.state.speed_fraction,
                hint="fraction of the chair's fastest speed",
            )
            self.gui_assist = gui.add_checkbox(
                "Safety assist", False, hint=_assist_hint(session.config.dynamics())
            )
            self.gui_assist_status = gui.add_markdown("Safety assist: off")
            gui.add_markdown(
                "Keys: **I** forward, **K** reverse, **J**/**L** turn, **U**/**O** "
                "forward-left/right, **space** stop. Or drag the puck beside the floor."
            )

    # -- wiring ---------------------------------------------------------------------------

    def handles(self) -> list[Any]:
        return [self.folder]

    def wire(self) -> None:
        s = self.session
        on = s.on_user
        on(self.gui_start, lambda _: self.start_run(), kind="on_click")
        on(self.gui_stop, lambda _: self.stop_run(), kind="on_click")
        on(self.gui_discard, lambda _: self.discard_run(), kind="on_click")
        on(self.gui_start_pose, self._start_pose)
        on(self.gui_speed, lambda v: setattr(s.state, "speed_fraction", float(v)))
        on(self.gui_assist, lambda v: self._assist(bool(v)))

        pad: tuple[tuple[viser.GuiButtonHandle, Direction], ...] = (
            (self.gui_forward, "forward"),
            (self.gui_reverse, "reverse"),
            (self.gui_left, "left"),
            (self.gui_right, "right"),
        )
        for button, direction in pad:
            self._wire_pad(button, direction)
        for label, key, directions in HOTKEYS:
            command = s.gui.add_command(label, hotkey=key)
            command.on_trigger(self._key_handler(directions))
            self._commands.append(command)
        stop = s.gui.add_command("Stop the chair", hotkey=STOP_HOTKEY)

        async def stop_now(_: object) -> None:
            s.drive.stop()

        stop.on_trigger(stop_now)
        self._commands.append(stop)

    def start_run(self) -> None:
        s = self.session
        busy = s.state.start_run()
        if busy is not None:
            s.notify("Run not started", busy, error=True)
            return
        s.clear_floor()
        s.place_at_start()
        self.buttons_recording()
        self.say(WAITING)
        self.show_assist(None)  # a new run: nothing asked, done or corrected yet

    def stop_run(self) -> None:
        s = self.session
        ended = s.state.stop_run()
        if ended is None:
            return
        s.save(ended, None)
        self.show_assist(None)  # the run is over: nothing more about correcting

    def discard_run(self) -> None:
        s = self.session
        if not s.state.discard_run():
            return
        s.clear_floor()
        s.place_at_start()
        self.buttons_idle()
        self.say("Run discarded: nothing stored.")
        self.show_assist(None)

    def show_stored(self, verdict: StoredVerdict, *, idle: bool) -> None:
        """What became of the run that ended; the buttons are free again once the tab is idle."""
        s = self.session
        if verdict.error is not None:
            s.notify("Run not stored", verdict.error, error=True)
        elif s.world is not None and verdict.world == s.world.name:
            self.say_verdict(verdict.text)
            if verdict.run_id is not None and verdict.rateable:
                s.select_for_rating(verdict.run_id)
        else:  # the tab has changed world since: say where the run went
            self.say_verdict(
                f"In world {verdict.world}: {verdict.text.split(' Not in the fit')[0]}"
            )
        if idle:
            self.buttons_idle()

    def _start_pose(self, value: str) -> None:
        """The person picked a start in the box: a world start's number, or the ghost chair's."""
        state = self.session.state
        if value == SUGGESTED_START:
            suggested = state.start_choice()[1]
            moved = suggested is not None and state.start_here(suggested)
        else:
            moved = state.set_start(int(value) - 1)
        if moved:
            self.session.place_at_start()

    def _assist(self, on: bool) -> None:
        self.session.state.set_assist(on)
        self.show_assist(None)

    def remove_commands(self) -> None:
        """Remove the keyboard commands (the folder goes with the rest of the main screen)."""
        for command in self._commands:
            command.remove()
        self._commands = []

    def _wire_pad(self, button: viser.GuiButtonHandle, direction: Direction) -> None:
        drive = self.session.drive

        async def held(_: object) -> None:
            drive.hold(direction)
            self._hint_if_idle()

        async def released(_: object) -> None:
            drive.release(direction)

        button.on_hold(held, callback_hz=20.0)
        button.on_click(released)

    def _key_handler(self, directions: tuple[Direction, ...]) -> Callable[[object], Any]:
        async def pressed(_: object) -> None:
            self.session.drive.key(*directions)
            self._hint_if_idle()

        return pressed

    def wire_joystick(self) -> None:
        """Drive by the puck of the world just drawn (the scene makes a new one per world)."""
        scene, drive = self.session.scene, self.session.drive
        stick = scene.joystick
        if stick is None:
            return

        async def dragged(event: Any) -> None:
            if event.phase == "end":
                drive.joystick_end()
                scene.set_knob(0.0, 0.0)
                return
            cx, cy, _ = stick.position
            dx = float(event.end_position[0]) - cx
            dy = float(event.end_position[1]) - cy
            reach = math.hypot(dx, dy)
            if reach > JOYSTICK_RADIUS:
                dx, dy = dx * JOYSTICK_RADIUS / reach, dy * JOYSTICK_RADIUS / reach
            drive.joystick(dy / JOYSTICK_RADIUS, -dx / JOYSTICK_RADIUS)
            scene.set_knob(dx, dy)
            self._hint_if_idle()

        stick.on_drag(dragged)

    # -- what it shows --------------------------------------------------------------------

    def say(self, text: str) -> None:
        """Put ``text`` in the drive status line (under the view lock: a stale tick cannot
        overwrite what an action said after its transition)."""
        with self.session.state.view_lock:
            self.gui_drive_status.content = text

    def say_verdict(self, text: str) -> None:
        """The verdict on a run that ended: kept up for a while over the "not recording" hint."""
        self._verdict_at = time.monotonic()
        self.say(text)

    def _hint_if_idle(self) -> None:
        """Driving while no run is recorded: say so (but leave a run's verdict up for a while)."""
        now = time.monotonic()
        if (
            self.session.state.is_(Mode.IDLE)
            and now - self._hint_at > 2.0
            and now - self._verdict_at > 6.0
        ):
            self._hint_at = now
            self.gui_drive_status.content = "Not recording: press **Start run** to drive."

    def buttons_recording(self) -> None:
        self.gui_start.disabled = True
        self.gui_stop.disabled = False
        self.gui_discard.disabled = False

    def buttons_saving(self) -> None:
        """A run is being stored: nothing to stop or discard, and no new run until it is in."""
        self.gui_start.disabled = True
        self.gui_stop.disabled = True
        self.gui_discard.disabled = True

    def buttons_idle(self) -> None:
        self.gui_start.disabled = False
        self.gui_stop.disabled = True
        self.gui_discard.disabled = True

    def show_start_poses(self, n: int) -> None:
        self._starts = n
        self.gui_start_pose.options = [str(i + 1) for i in range(n)]
        self.gui_start_pose.value = "1"

    def show_start(self, index: int | None, suggested: Pose | None) -> None:
        """The *Start pose* box shows the start chosen: world start ``index`` (from 0), or None
        for the ghost chair's, an entry of its own once *Start from here* chose one."""
        options = [str(i + 1) for i in range(self._starts)]
        if suggested is not None:
            options.append(SUGGESTED_START)
        value = SUGGESTED_START if index is None else str(index + 1)
        if tuple(self.gui_start_pose.options) != tuple(options):
            self.gui_start_pose.options = options
        self.gui_start_pose.value = value

    def show_assist(self, step: ExecutedStep | None) -> None:
        """The *Safety assist* readout for the chair's last executed ``step`` (None: no step of
        a run being driven, e.g. a new run, a world change, the assist switched); under the view
        lock, so a stale tick cannot overwrite what an action showed after its transition."""
        state = self.session.state
        with state.view_lock:
            self.gui_assist_status.content = assist_readout(state.assist_info(), step)

    def show_correction(self, pose: np.ndarray | None, result: Any) -> None:
        """While the assist is on: the next 1.5 s under the asked and the applied command (the
        two paths coincide when it does not correct)."""
        s = self.session
        if pose is None or result is None:
            s.scene.draw_correction(None, None)
            return
        dynamics = s.config.dynamics()
        t: Any = np.linspace(0.0, 1.5, 16)  # Unicycle.step takes one dt per row
        x = np.broadcast_to(pose, (len(t), 3))
        asked = dynamics.step(x, np.broadcast_to(result.u_nominal, (len(t), 2)), t)
        applied = dynamics.step(x, np.broadcast_to(result.u, (len(t), 2)), t)
        s.scene.draw_correction(asked, applied)


def _assist_hint(dynamics: ControlAffine) -> str:
    """The *Safety assist* switch's hint, with the assist's top speed."""
    top = FilterConfig().top_speed(dynamics)
    speed = (
        f"; at most {top:.2f} m/s, what the chair can stop from within its look-ahead"
        if top
        else ""
    )
    return f"filter every command through the learned h{speed}"
