"""The main screen of a tab with a profile open: the profile, *World*, the status line, the
legend and the panels, and *Switch profile*; built on login, removed as one on logout."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import viser

from app.panels.drive import DrivePanel
from app.panels.files import FilesPanel
from app.panels.layers import LayersPanel
from app.panels.rank import RankPanel
from app.panels.replay import ReplayPanel
from app.panels.suggest import SuggestPanel
from app.text import md
from casl.data.world import list_worlds

if TYPE_CHECKING:
    from app.panels.tab import Tab


class MainScreen:
    def __init__(self, tab: Tab, profile: str, world: str):
        gui = tab.gui
        self.gui_profile = gui.add_markdown(f"**Profile:** {md(profile)}", order=1)
        self.gui_world: Any = gui.add_dropdown("World", list_worlds(), initial_value=world, order=2)
        self.gui_status = gui.add_markdown("Runs: 0", order=3)
        self.drive = DrivePanel(tab)
        self.rank = RankPanel(tab)
        self.replay = ReplayPanel(tab)
        self.suggest = SuggestPanel(tab)
        self.layers = LayersPanel(tab)
        self.panels: list[Any] = [
            self.drive,
            self.suggest,
            self.rank,
            self.layers,
            self.replay,
            FilesPanel(tab),
        ]
        self.gui_logout = gui.add_button("Switch profile", order=9, icon=viser.Icon.LOGOUT)
        self._tab = tab

    def wire(self, world_chosen: Callable[[str], None], logout: Callable[[], None]) -> None:
        self._tab.on_user(self.gui_world, lambda name: world_chosen(str(name)))
        for panel in self.panels:
            panel.wire()
        self._tab.on_user(self.gui_logout, lambda _: logout(), kind="on_click")

    def show_world(self, name: str) -> None:
        if self.gui_world.value != name:
            self.gui_world.value = name

    def remove(self) -> None:
        handles = [
            self.gui_profile,
            self.gui_world,
            self.gui_status,
            self.gui_logout,
            *[h for p in self.panels for h in p.handles()],
        ]
        for handle in handles:
            handle.remove()
        self.drive.remove_commands()
