"""Resume tokens: what brings a reloaded tab back to its profile, world and storage session.

A token is random (``secrets.token_urlsafe``), kept in the tab's local storage and here, valid
for :data:`RESUME_SECONDS` after its last use. Its own class (thread-safe, one lock) so that the
server holds the tokens and the session only asks for them through its host (app.host)."""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass

RESUME_SECONDS = 12 * 3600.0  # a token brings a reloaded tab back for this long after last use


@dataclass
class Resume:
    """What a token stands for."""

    profile_id: int
    world: str
    storage_session: int | None
    last_seen: float  # [s] on the tokens' clock
    note: str | None = None  # told to the tab that comes back with this token


class ResumeTokens:
    """The live tokens (module docstring). ``clock``: seconds, monotonic."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._lock = threading.Lock()
        self._entries: dict[str, Resume] = {}

    @staticmethod
    def new() -> str:
        return secrets.token_urlsafe(32)

    def remember(
        self, token: str, profile_id: int, world: str, storage_session: int | None
    ) -> None:
        """Point ``token`` at a profile's world and storage session (a note left stays)."""
        with self._lock:
            old = self._entries.get(token)
            note = old.note if old is not None else None
            self._entries[token] = Resume(profile_id, world, storage_session, self._clock(), note)

    def touch(self, token: str) -> None:
        with self._lock:
            if token in self._entries:
                self._entries[token].last_seen = self._clock()

    def valid(self, token: str) -> Resume | None:
        """The entry of ``token`` if it is still valid (its use counts as use)."""
        with self._lock:
            entry = self._entries.get(token)
            now = self._clock()
            if entry is None or now - entry.last_seen > RESUME_SECONDS:
                return None
            entry.last_seen = now
            return entry

    def leave_note(self, token: str, note: str) -> bool:
        """Keep ``note`` for the tab that comes back with ``token``; False if there is none."""
        with self._lock:
            if token not in self._entries:
                return False
            self._entries[token].note = note
            return True

    def take_note(self, token: str) -> str | None:
        with self._lock:
            entry = self._entries.get(token)
            if entry is None:
                return None
            note, entry.note = entry.note, None
            return note

    def forget(self, token: str) -> None:
        with self._lock:
            self._entries.pop(token, None)

    def sweep(self, live: Collection[str], idle: float) -> list[Resume]:
        """Drop the expired tokens; return the entries no live tab holds that were unused for
        ``idle`` seconds (their storage sessions are to be ended)."""
        now = self._clock()
        with self._lock:
            stale = [
                e for t, e in self._entries.items() if t not in live and now - e.last_seen > idle
            ]
            for t in [t for t, e in self._entries.items() if now - e.last_seen > RESUME_SECONDS]:
                self._entries.pop(t, None)
            return stale


__all__ = ["RESUME_SECONDS", "Resume", "ResumeTokens"]
