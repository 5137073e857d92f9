"""The first screen: open (or create) a profile by name and optional PIN."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.text import md
from casl.core.errors import CaslError, InvalidConfig, ProfileNotFound
from casl.data.world import World

if TYPE_CHECKING:
    from app.panels.tab import Tab

DEFAULT_WORLD = "paper"
RESUME_KEY = "casl.resume"


class LoginPanel:
    """The *Profile* folder; removed once a profile is open."""

    def __init__(self, session: Tab):
        self.session = session
        self._folder: Any = None

    def build(self) -> None:
        s = self.session
        gui = s.gui
        world = World.load(DEFAULT_WORLD)  # something to look at while choosing a profile
        s.scene.draw_world(world)
        start = world.starts[0]
        s.scene.set_pose(start.x, start.y, start.heading)
        self._folder = gui.add_folder("Profile", order=0)
        with self._folder:
            gui.add_markdown(
                "Teach the wheelchair where **you** feel unsafe: open your profile "
                "(a new name creates one; a PIN is optional)."
            )
            self.gui_name = gui.add_text("Profile name", "", hint="letters, digits, spaces, _ . -")
            self.gui_pin: Any = gui.add_text(
                "PIN",
                "",
                hint="4 to 64 characters; needed for a new profile on this shared server"
                if s.shared
                else "optional: 4 to 64 characters",
            )
            self.gui_open = gui.add_button("Open profile", color="blue")
            if s.shared:  # served to a network: who uses this server is nobody else's business
                self.gui_known = gui.add_markdown(
                    "This server is shared on a network: profile names are not listed, and a new "
                    "profile needs a PIN."
                )
            else:
                names = [p.name for p in s.store.list_profiles()][:30]
                listing = ", ".join(md(n) for n in names) if names else "none yet"
                self.gui_known = gui.add_markdown(f"Existing profiles: {listing}")
        s.on_user(self.gui_open, lambda _: self._open_clicked(), kind="on_click")

    def remove(self) -> None:
        if self._folder is not None:
            self._folder.remove()
            self._folder = None

    def _open_clicked(self) -> None:
        self._open(self.gui_name.value.strip(), self.gui_pin.value or None)

    def _open(self, name: str, pin: str | None) -> None:
        s = self.session
        store = s.store
        created = False
        try:
            try:
                store.profile_info(name)
            except ProfileNotFound:
                if s.shared and not pin:
                    raise InvalidConfig(
                        "this server is shared on a network: choose a PIN (4 to 64 characters) "
                        "for the new profile"
                    ) from None
                store.create_profile(name, pin)
                created = True
            profile = store.open_profile(name, pin)
        except CaslError as exc:
            s.notify("Profile not opened", str(exc), error=True)
            return
        self.gui_pin.value = ""
        s.signed_in(profile, created=created)
