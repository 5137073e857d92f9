"""What a tab (:class:`app.session.Session`) needs of the running app, and no more: the narrow
interface the server (:class:`app.server.CaslApp`) offers it, as the panels see the tab through
:class:`app.panels.tab.Tab`. The session never imports the server."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from app.profiles import ProfileHub
    from app.verifying import VerifyService
    from casl.storage import ProfileStore, Store


class SessionHost(Protocol):
    """The app as a tab sees it: the store and its sharing, the profiles' shared state, the
    verifier, and the resume tokens (:mod:`app.tokens`) by name."""

    store: Store
    shared: bool  # served beyond loopback
    verifier: VerifyService

    def hub_for(self, profile: ProfileStore) -> ProfileHub: ...

    def new_token(self) -> str: ...

    def remember(
        self, token: str, hub: ProfileHub, world: str, storage_session: int | None
    ) -> None: ...

    def resume(self, token: str) -> tuple[ProfileHub, str, int | None] | None: ...

    def leave_note(self, token: str, note: str) -> None: ...

    def take_note(self, token: str) -> str | None: ...

    def forget(self, token: str) -> None: ...


__all__ = ["SessionHost"]
