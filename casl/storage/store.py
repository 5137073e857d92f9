"""The :class:`Store`: one SQLite file of profiles, where the file lives, and profile names."""

from __future__ import annotations

import os
import sqlite3
import sys
import time
import unicodedata
from collections.abc import Callable
from contextlib import AbstractContextManager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlite_utils import Database

from casl.core.errors import (
    InvalidConfig,
    InvalidProfileName,
    PinRequired,
    ProfileExists,
    ProfileLocked,
    ProfileNotFound,
    StorageError,
    WrongPin,
)
from casl.storage import pins
from casl.storage.connection import Connections
from casl.storage.profile import ProfileStore, opened
from casl.storage.records import ProfileInfo
from casl.storage.schema import migrations

NAME_MAX = 40
BUSY_TIMEOUT_S = 30.0


def default_db_path() -> Path:
    """``$CASL_DB`` if set, else ``casl.db`` in the user data directory
    (``$XDG_DATA_HOME/casl`` or ``~/.local/share/casl``; ``%LOCALAPPDATA%\\casl`` on Windows,
    ``~/Library/Application Support/casl`` on macOS)."""
    if os.environ.get("CASL_DB"):
        return Path(os.environ["CASL_DB"]).expanduser()
    if sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        base = Path(os.environ["LOCALAPPDATA"])
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Application Support"
    else:
        base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return base / "casl" / "casl.db"


def validate_profile_name(name: object) -> str:
    """The name in NFC form, or :class:`InvalidProfileName`: 1 to 40 letters, digits, spaces,
    ``_ . -``, starting with a letter or digit, no space at either end."""
    if not isinstance(name, str):
        raise InvalidProfileName(f"a profile name must be text, got {type(name).__name__}")
    name = unicodedata.normalize("NFC", name)
    if not 1 <= len(name) <= NAME_MAX:
        raise InvalidProfileName(
            f"a profile name needs 1 to {NAME_MAX} characters, got {len(name)}"
        )
    bad = next((c for c in name if not (c.isalnum() or c in " _.-")), None)
    if bad is not None:
        raise InvalidProfileName(
            f"a profile name may hold letters, digits, spaces and _ . - only; {bad!r} is not allowed"
        )
    if not name[0].isalnum() or name[-1] == " ":
        raise InvalidProfileName(
            "a profile name must start with a letter or digit and not end in a space"
        )
    return name


def _name_key(name: str) -> str:
    return name.casefold()


def _not_found(name: str) -> ProfileNotFound:
    return ProfileNotFound(
        f"no profile called {name!r}; create it with `casl profiles create`", name=name
    )


class Store:
    """One SQLite file of profiles; safe to share between threads (see :mod:`casl.storage`).

    ``clock``: seconds since the epoch, for timestamps and PIN lockouts (tests inject a fake one).
    ``power_safe``: ``synchronous=FULL``, a commit survives a power cut (one fsync per write, 0.3 to
    4 ms here); False: ``NORMAL``, still atomic and safe against a killed process, but a power cut
    may lose the last commits. ``read_only``: a file on read-only media or without write
    permission, opened for reading only (listing, exporting, fitting into a file); every change
    raises :class:`casl.StorageError`, and its schema must be current (no migration can run).
    """

    _INFO_SQL = """SELECT p.id, p.name, p.pin_hash IS NOT NULL AS has_pin, p.created, p.locked_until,
        (SELECT count(*) FROM demonstrations d WHERE d.profile_id = p.id) AS n_runs,
        (SELECT count(*) FROM models m WHERE m.profile_id = p.id) AS n_models FROM profiles p"""

    def __init__(
        self,
        path: str | os.PathLike[str] | None = None,
        *,
        clock: Callable[[], float] = time.time,
        busy_timeout: float = BUSY_TIMEOUT_S,
        power_safe: bool = True,
        read_only: bool = False,
    ):
        if path is not None and str(path) in ("", ":memory:"):
            raise InvalidConfig("the store needs a file: each thread opens its own connection")
        self.path = Path(path).expanduser() if path is not None else default_db_path()
        self.clock = clock
        self.read_only = read_only
        self._connections = Connections(
            self.path,
            busy_timeout=float(busy_timeout),
            synchronous="FULL" if power_safe else "NORMAL",
            read_only=read_only,
        )
        if read_only:
            self._check_current()
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(
                f"cannot create the folder of {str(self.path)!r}: {exc.strerror}"
            ) from exc
        try:
            db = self._db()
            with self._write():
                migrations.apply(db)
        except sqlite3.DatabaseError as exc:
            self.close()
            raise StorageError(f"{str(self.path)!r} is not a usable casl database: {exc}") from exc
        except BaseException:
            self.close()
            raise

    def _check_current(self) -> None:
        """A store opened read-only cannot migrate: its schema must be this version's already."""
        if not self.path.is_file():
            raise StorageError(f"no database at {str(self.path)!r}")
        try:
            pending = migrations.pending(self._db())
        except sqlite3.DatabaseError as exc:
            self.close()
            raise StorageError(f"{str(self.path)!r} is not a usable casl database: {exc}") from exc
        if pending:
            self.close()
            raise StorageError(
                f"{str(self.path)!r} is read-only and from an older casl (it needs "
                f"{pending[0].name}): copy it somewhere writable to upgrade it"
            )

    # connections and transactions (casl.storage.connection)
    @property
    def connections(self) -> Connections:
        """This store's per-thread connections and their write and read transactions (what a
        :class:`ProfileStore` reads and writes through)."""
        return self._connections

    def _db(self) -> Database:
        return self._connections.db()

    def _write(self) -> AbstractContextManager[Database]:
        return self._connections.write()

    def _read(self) -> AbstractContextManager[Database]:
        return self._connections.read()

    def now(self) -> str:
        return datetime.fromtimestamp(self.clock(), UTC).isoformat(timespec="milliseconds")

    def close(self) -> None:
        """Close every thread's connection; the store is unusable afterwards."""
        self._connections.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``'s verdict: ``"ok"`` for an intact file."""
        rows = self._db().execute("PRAGMA integrity_check").fetchall()
        return "\n".join(str(r[0]) for r in rows)

    # profiles
    def create_profile(self, name: str, pin: str | None = None) -> ProfileInfo:
        """A new profile; :class:`ProfileExists` if the name is taken (letter case ignored)."""
        name = validate_profile_name(name)
        pin_hash = pins.new_pin_hash(pin)
        with self._write() as db:
            if list(db.query("SELECT 1 FROM profiles WHERE name_key = ?", [_name_key(name)])):
                raise ProfileExists(f"a profile called {name!r} exists already", name=name)
            db.execute(
                "INSERT INTO profiles (name, name_key, pin_hash, created) VALUES (?, ?, ?, ?)",
                [name, _name_key(name), pin_hash, self.now()],
            )
        return self.profile_info(name)

    def _info(self, row: dict[str, Any]) -> ProfileInfo:
        until = row["locked_until"]
        return ProfileInfo(
            id=row["id"],
            name=row["name"],
            has_pin=bool(row["has_pin"]),
            created=row["created"],
            n_runs=row["n_runs"],
            n_models=row["n_models"],
            locked_until=until if until is not None and until > self.clock() else None,
        )

    def list_profiles(self) -> list[ProfileInfo]:
        """Every profile, by name."""
        rows = self._db().query(self._INFO_SQL + " ORDER BY p.name_key")
        return [self._info(r) for r in rows]

    def profile_info(self, name: str) -> ProfileInfo:
        key = _name_key(validate_profile_name(name))
        rows = list(self._db().query(self._INFO_SQL + " WHERE p.name_key = ?", [key]))
        if not rows:
            raise _not_found(name)
        return self._info(rows[0])

    def _checked(self, name: str, pin: str | None, *, delete: bool = False) -> dict[str, Any]:
        """The profile row if ``pin`` opens it (and delete it), in one transaction that commits the
        wrong-PIN counters even when it refuses."""
        name = validate_profile_name(name)
        if self.read_only and not delete:
            return self._checked_read_only(name, pin)
        failure: StorageError | None = None
        with self._write() as db:
            rows = list(db.query("SELECT * FROM profiles WHERE name_key = ?", [_name_key(name)]))
            if not rows:
                raise _not_found(name)
            row = rows[0]
            try:
                pins.admit(db, row, pin, self.clock)
            except (WrongPin, ProfileLocked) as exc:
                failure = exc  # commit the counters, then raise
            else:
                if delete:
                    db.execute("DELETE FROM profiles WHERE id = ?", [row["id"]])
        if failure is not None:
            raise failure
        return row

    def _checked_read_only(self, name: str, pin: str | None) -> dict[str, Any]:
        """:meth:`_checked` where nothing can be written: the PIN is checked, a wrong one is not
        counted (the file cannot take the count; whoever can read it can read its data anyway)."""
        with self._read() as db:
            rows = list(db.query("SELECT * FROM profiles WHERE name_key = ?", [_name_key(name)]))
        if not rows:
            raise _not_found(name)
        row = rows[0]
        now = self.clock()
        if row["pin_hash"] is None:
            return row
        if row["locked_until"] is not None and row["locked_until"] > now:
            raise ProfileLocked(row["name"], row["locked_until"], now)
        if pin is None:
            raise PinRequired(f"profile {row['name']!r} needs its PIN")
        if len(pin) > pins.PIN_MAX or not pins.pin_matches(pin, row["pin_hash"]):
            raise WrongPin(f"wrong PIN for profile {row['name']!r}")
        return row

    def open_profile(self, name: str, pin: str | None = None) -> ProfileStore:
        """A handle on one profile's data; :class:`WrongPin`/:class:`PinRequired`/
        :class:`ProfileLocked` if its PIN does not open it."""
        row = self._checked(name, pin)
        return ProfileStore(self, row["id"], row["name"], _opened=opened)

    def delete_profile(self, name: str, pin: str | None = None) -> None:
        """Delete a profile and everything it owns (its PIN is checked as by
        :meth:`open_profile`)."""
        self._checked(name, pin, delete=True)
