"""One browser tab: wiring of its :class:`app.tabstate.TabState` (mode, world, chair, run, every
transition), its panels (:mod:`app.panels`, which see it as :class:`app.panels.tab.Tab`) and its
scene. Callers: viser's callback threads (user actions), the tick thread (:meth:`tick`), the I/O
thread (:meth:`run_stored`), the fit thread (:meth:`profile_changed`). Nothing here holds the
state's lock while drawing, storing or notifying; ``_actions`` serialises the user's actions."""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import viser

from app.drive import DriveInput
from app.panels.drive import HOTKEYS
from app.panels.login import DEFAULT_WORLD, RESUME_KEY, LoginPanel
from app.panels.main import MainScreen
from app.panels.rank import any_ended_well
from app.profiles import ProfileHub
from app.runs import StoredVerdict, hand_over
from app.scene import HALO_IDLE, SceneView
from app.tabstate import (
    ASSIST_READY,
    DT,
    NO_SAFE_RUN,
    EndedRun,
    Mode,
    StepPlan,
    TabState,
    TickReport,
)
from app.ticks import TRAIL_EVERY, run_tick, show_tick
from casl.core.errors import CaslError
from casl.data.world import World, list_worlds
from casl.filter import SafetyFilter
from casl.storage import ProfileStore, Store

if TYPE_CHECKING:
    from app.host import SessionHost

log = logging.getLogger(__name__)


@functools.cache
def bundled_world(name: str) -> World:
    """The bundled world ``name``, one object for every tab (a ``World`` is frozen): the tick
    steps the chairs of one world together (:func:`casl.simulation.sim.step_many` groups by
    world)."""
    return World.load(name)


class Session:
    """One tab (see the module docstring); implements :class:`app.panels.tab.Tab`."""

    def __init__(self, app: SessionHost, client: viser.ClientHandle):
        self.app = app
        self.store: Store = app.store
        self.shared: bool = app.shared  # served beyond loopback
        self.client = client
        self.id = client.client_id
        self.gui = client.gui
        self.state = TabState()
        self.config = self.state.config
        self._actions = threading.RLock()
        self.drive = DriveInput()
        self.scene = SceneView(client, radius=self.config.radius, lookahead=self.config.lookahead)
        self.hub: ProfileHub | None = None
        self.storage_session: int | None = None
        self.token: str | None = None
        self.poses_sent = 0  # for the load benchmark and tests
        self.login = LoginPanel(self)
        self.screen: MainScreen | None = None  # once a profile is open

    # -- the Tab interface ----------------------------------------------------------------

    @property
    def world(self) -> World | None:
        return self.state.world

    def on_user(
        self, handle: Any, action: Callable[[Any], None], *, kind: str = "on_update"
    ) -> None:
        """Run ``action(value)`` when the *user* changes ``handle`` (viser also calls back when the
        server sets a value, with ``event.client`` None, which would loop)."""

        def callback(event: Any) -> None:
            if event.client is not None:
                self._safely(lambda: action(event.target.value))

        getattr(handle, kind)(callback)

    def notify(self, title: str, body: str, *, error: bool = False, keep: bool = False) -> None:
        """A notification (plain text in viser: no escaping needed, none done); errors and
        ``keep`` ones stay until closed."""
        try:
            self.client.add_notification(
                title,
                body,
                auto_close_seconds=None if error or keep else 6.0,
                color="red" if error else None,
                with_close_button=True,
            )
        except Exception:  # the tab may be gone
            log.debug("notification to a closed tab dropped")

    # -- login ----------------------------------------------------------------------------

    def start(self) -> None:
        """The first screen: resume the tab's last profile, or ask for one."""
        try:
            token = self.client.local_storage.get_item(RESUME_KEY, timeout=3.0)
        except (RuntimeError, TimeoutError):
            token = None
        resume = self.app.resume(token) if token else None
        if resume is None:
            self.login.build()
            return
        hub, world_name, storage_session = resume
        self.token = token
        note = self.app.take_note(token) if token else None
        self._enter(hub, world_name, storage_session)
        self.notify("Welcome back", f"Profile {hub.name}, world {world_name}.")
        if note:
            self.notify("While you were away", note, keep=True)

    def signed_in(self, profile: ProfileStore, *, created: bool) -> None:
        with self._actions:
            if self.hub is not None or not self.state.is_(Mode.LOGIN):
                return  # a double click on Open profile
            hub = self.app.hub_for(profile)
            self.token = self.app.new_token()
            self.client.local_storage.set_item(RESUME_KEY, self.token)
            if created:
                self.notify("Profile created", f"Welcome, {profile.name}.")
            self._enter(hub, DEFAULT_WORLD, None)

    def _enter(self, hub: ProfileHub, world_name: str, storage_session: int | None) -> None:
        self.login.remove()
        self.hub = hub
        world_name = world_name if world_name in list_worlds() else DEFAULT_WORLD
        # The browser gets the screen in one message, wired and with its world open: a control
        # it showed before its callback was registered (or before the world was set) dropped
        # the click (a UI test's "Load example runs" stayed at "Runs: 0").
        with self.client.atomic():
            self.screen = MainScreen(self, hub.name, world_name)  # the dropdown starts on it
            self.screen.wire(lambda name: self._set_world(name, None), self._logout)
            hub.subscribe(self.id, self)
            self._set_world(world_name, storage_session)

    def _logout(self) -> None:
        with self._actions:
            ended = self.state.logout()
            self.save(ended, "you switched profile")
            self.clear_floor()
            if self.hub is not None:
                self.hub.unsubscribe(self.id)
                self._end_storage_session()
            if self.token:
                self.app.forget(self.token)
                self.client.local_storage.remove_item(RESUME_KEY)
            self.token = self.hub = None
            if self.screen is not None:
                self.screen.remove()
            self.screen = None
            self.login.build()

    # -- worlds ---------------------------------------------------------------------------

    def _set_world(self, name: str, storage_session: int | None) -> None:
        assert self.hub is not None and self.screen is not None
        drive = self.screen.drive
        with self._actions:
            if self.world is not None and name == self.world.name:
                return
            world = bundled_world(name)
            ended = self.state.change_world(world)
            self.save(ended, f"you changed the world to {name}")
            if (
                storage_session is None or self.storage_session is not None
            ):  # a resumed tab keeps its own
                self._end_storage_session()
                storage_session = self.hub.store.start_session(world.name)
            self.storage_session = storage_session
            assert self.screen is not None
            self.screen.show_world(name)
            self.screen.suggest.clear()
            self.clear_floor()
            if ended is None:
                drive.say("Press **Start run**, then drive.")
            drive.show_start_poses(len(world.starts))
            self.scene.draw_world(world)
            drive.wire_joystick()
            self.place_at_start()
            if not self.state.is_(Mode.SAVING):
                drive.buttons_idle()
            if self.token:
                self.app.remember(self.token, self.hub, world.name, storage_session)
            view = self.hub.view(world.name)
            self.profile_changed(world.name, "runs")
            self._show_model(view)
            self.hub.ensure_model(world)

    def _end_storage_session(self) -> None:
        if self.hub is not None and self.storage_session is not None:
            self.hub.end_session(self.storage_session)
        self.storage_session = None

    def place_at_start(self) -> None:
        """Put the chair on the chosen start pose, and show which it is in the *Start pose* box
        (a world start's number, or the ghost chair's)."""
        pose = self.state.start_pose()
        if pose is not None:
            self.scene.set_pose(*pose)
            self.scene.set_halo(HALO_IDLE)
        self.show_start()

    def show_start(self) -> None:
        """Show the chosen start in the *Start pose* box (the chair stays where it is)."""
        if self.screen is not None:
            self.screen.drive.show_start(*self.state.start_choice())

    # -- runs -----------------------------------------------------------------------------

    def clear_floor(self) -> None:
        self.drive.stop()
        with self.state.view_lock:  # after a stale tick's trail, not before it
            self.scene.draw_trail(None)
            self.scene.draw_correction(None, None)

    def save(self, ended: EndedRun | None, because: str | None) -> None:
        """Hand a run that ended to the I/O thread (``because``: why it ended early)."""
        if ended is not None and self.hub is not None:
            self.drive.stop()
            self.scene.draw_correction(None, None)
            hand_over(self, ended, because, self.hub, self.storage_session)

    def run_stored(self, verdict: StoredVerdict) -> None:
        """On the I/O thread, after a run was stored (or was not): say so, free the buttons."""
        idle = self.state.saved()
        if not self.state.is_(Mode.CLOSED) and self.screen is not None:
            self.screen.drive.show_stored(verdict, idle=idle or self.state.is_(Mode.IDLE))

    def select_for_rating(self, run_id: int) -> None:
        if self.screen is not None:
            self.screen.rank.select(run_id)

    # -- what the hub tells us ------------------------------------------------------------

    def profile_changed(self, world: str, what: str) -> None:
        here = self.world.name if self.world is not None else None
        if self.state.is_(Mode.CLOSED) or self.hub is None or world != here:
            return
        view = self.hub.view(world)
        assert self.screen is not None
        if what == "runs":
            self.scene.draw_runs(view.runs)
            ratings, comfortable = self.hub.ratings()
            self.screen.rank.show(view, ratings, comfortable)
            self.screen.replay.show(view)
            self.screen.rank.show_question(view)
        elif what == "model":
            self._show_model(view)
            self.screen.rank.show_question(view)
            self.screen.suggest.model_changed(view)
        # last, so a status that names a fit means its drawing is already on the floor
        self.screen.gui_status.content = self.screen.rank.status_line(view)

    def _show_model(self, view: Any) -> None:
        assert self.screen is not None
        product = view.product
        self.scene.draw_model(product.drawing if product is not None else None)
        new_filter, note = None, "no model yet"
        if product is not None:
            try:
                new_filter = SafetyFilter(product.model, self.config.dynamics())
                # h from the profile's margins rests on its runs in other worlds too
                margins = "margins" in product.model.info
                note = ASSIST_READY if margins or any_ended_well(view.runs) else NO_SAFE_RUN
            except CaslError as exc:
                note = f"unavailable: {exc}"
        self.state.set_filter(new_filter, note)
        self.screen.drive.show_assist(None)
        self.screen.layers.verify(self.app.verifier, product)

    # -- the 50 Hz tick -------------------------------------------------------------------

    def tick(self, k: int) -> None:
        """One tick of this tab alone (:func:`app.ticks.run_tick` ticks all tabs at once)."""
        run_tick([self], k)

    def tick_begin(self, k: int) -> StepPlan | TickReport | None:
        """The tick thread's first pass: plan the chair's step (never waits for a lock)."""
        k += self.id  # the 5 Hz extras are staggered by tab
        return self.state.begin_step(self.drive.command(), trail=k % TRAIL_EVERY == 0)

    def tick_end(self, k: int, report: TickReport, *, grouped: bool = False) -> None:
        """The tick thread's last pass: draw what the tick did; hand an ended run over.
        ``grouped``: the tick holds this tab's messages (:func:`app.viser_compat.one_wake`)."""
        drive, replay = (self.screen.drive, self.screen.replay) if self.screen else (None, None)
        if show_tick(
            self.scene, drive, replay, report, k, self.state, stagger=self.id, grouped=grouped
        ):
            self.poses_sent += 1
        if report.ended is not None:
            self.save(report.ended, None)

    # -- teardown -------------------------------------------------------------------------

    def close(self) -> None:
        """The tab is gone: stop driving, drop the subscription. A run being recorded is
        discarded; the tab that reloads says so."""
        discarded = self.state.close()
        self.drive.stop()
        if self.hub is not None:
            self.hub.unsubscribe(self.id)
        if discarded and self.token:
            self.app.leave_note(
                self.token,
                "The run you were recording was discarded when the "
                "page closed or reloaded: nothing of it was stored.",
            )

    def _safely(self, action: Callable[[], None]) -> None:
        """Run a user action; library errors become a message, bugs are logged and reported."""
        if self.state.is_(Mode.CLOSED):
            return
        try:
            action()
        except CaslError as exc:
            self.notify("That did not work", str(exc), error=True)
        except Exception as exc:
            log.exception("action failed in tab %s", self.id)
            self.notify("Something went wrong", f"{type(exc).__name__}: {exc}", error=True)


__all__ = ["DT", "HOTKEYS", "Session"]
