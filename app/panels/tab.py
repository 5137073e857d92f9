"""What a panel may use of its tab: :class:`Tab`, the narrow interface of
:class:`app.session.Session`.

Panels build GUI controls and turn their events into these calls; they read the tab's state only
through :class:`app.tabstate.TabState`'s public methods, and never take its lock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import viser

from app.drive import DriveInput
from app.profiles import ProfileHub
from app.scene import SceneView
from app.tabstate import EndedRun, TabState
from casl.data.world import World
from casl.simulation.sim import WheelchairConfig
from casl.storage import ProfileStore, Store


class Tab(Protocol):
    client: viser.ClientHandle
    gui: viser.GuiApi
    scene: SceneView
    drive: DriveInput
    state: TabState
    config: WheelchairConfig
    hub: ProfileHub | None
    store: Store
    shared: bool  # served beyond loopback: list no profile names, ask every new profile for a PIN

    @property
    def world(self) -> World | None: ...

    def on_user(
        self, handle: Any, action: Callable[[Any], None], *, kind: str = "on_update"
    ) -> None: ...

    def notify(self, title: str, body: str, *, error: bool = False, keep: bool = False) -> None: ...

    def signed_in(self, profile: ProfileStore, *, created: bool) -> None: ...

    def save(self, ended: EndedRun | None, because: str | None) -> None:
        """Hand a run that ended to the I/O thread (``because``: why it ended early, if it did)."""
        ...

    def clear_floor(self) -> None:
        """Stop the chair; remove the trail and the assist's paths."""
        ...

    def select_for_rating(self, run_id: int) -> None: ...

    def place_at_start(self) -> None:
        """Put the chair on the chosen start pose (and show it in the *Start pose* box)."""

    def show_start(self) -> None:
        """Show the chosen start in the *Start pose* box (the chair stays where it is)."""


__all__ = ["Tab"]
