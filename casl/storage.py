"""Profiles, sessions, runs, rankings and fitted models in one SQLite file.

Each person who teaches the chair has a *profile*; everything else belongs to exactly one profile.
The schema is applied with sqlite-utils ``Migrations`` whenever a :class:`Store` opens a file (see
``docs/storage.md`` for the tables). Connections run in WAL mode with foreign keys on,
``synchronous=FULL`` and a busy timeout.

Public API (everything raises :class:`casl.CaslError` subclasses, see :mod:`casl.errors`)::

    store = Store(path=None, *, clock=time.time, busy_timeout=30.0, power_safe=True)
    # path None: default_db_path()
    store.create_profile(name, pin=None) -> ProfileInfo
    store.list_profiles() -> list[ProfileInfo]
    store.profile_info(name) -> ProfileInfo
    store.open_profile(name, pin=None) -> ProfileStore  # checks the PIN, counts wrong ones
    store.delete_profile(name, pin=None)                # the PIN too, if the profile has one
    store.close()                                       # or use ``with Store(...) as store:``

    profile = store.open_profile("alice", pin="2468")
    profile.start_session(world) -> int;  profile.end_session(session_id);  profile.sessions()
    profile.add_run(demo_or_arrays, *, outcome=None, session_id=None, world=None, assist=None,
                    dt=None, clearance=None, dynamics=None, dynamics_params=None,
                    metadata=None) -> StoredRun
    profile.runs(world=None) -> list[StoredRun];  profile.run(run_id);  profile.samples(run_id)
    profile.delete_run(run_id)
    profile.set_ranking(order, comfortable_from=None);  profile.set_ratings(ratings, comfortable_from)
    profile.clear_ranking();  profile.ranking() -> Ranking;  profile.ranking_history()
    profile.dataset(world=None, *, rewards=None) -> casl.Dataset
    profile.dataset_with_run_ids(world=None, *, rewards=None) -> tuple[casl.Dataset, tuple[int, ...]]
    profile.import_dataset(dataset, *, source=None) -> list[StoredRun]   # all or nothing
    profile.export_dataset(path=None, *, world=None, rewards=None) -> casl.Dataset
    profile.save_model(result_or_model, *, run_ids=None, metrics=None) -> StoredModel
    profile.fit(config=None, *, world=None, rewards=None) -> tuple[FitResult, StoredModel]
    profile.latest_model() -> SafetyModel | None;  profile.model(model_id);  profile.models()
    profile.export_model(path) -> SafetyModel
    profile.set_pin(pin)                                # None removes it

**Threads.** A :class:`Store` and its :class:`ProfileStore` handles may be shared by any number of
threads: every thread gets its own SQLite connection (``threading.local``), writers in one process
take turns on a lock and open their transaction with ``BEGIN IMMEDIATE`` (so another process's writer
makes them wait for the busy timeout instead of failing with "database is locked"); readers never
wait in WAL mode and see one consistent snapshot per call. Do not share a store across ``fork()``:
open a new one in the child.

**Durability.** Every call that writes is one transaction: a run and its samples, a whole import, a
ranking change and its history row. After a crash (a killed process or a power cut) each of them
is either all there or not there at all; with the default ``power_safe=True``
(``synchronous=FULL``) a call that has returned also survives a power cut.

**Isolation.** A :class:`ProfileStore` is only made by :meth:`Store.open_profile`, which checks the
PIN; every query it runs is filtered by its profile id, and run, session and model ids of another
profile are reported as not found. Sessions and imports are tied to runs by composite foreign keys
``(id, profile_id)``, so not even a bug here could attach one profile's run to another's session.
Profile names are validated (:func:`validate_profile_name`) and only ever passed as SQL parameters.

**PINs.** Stored only as a salted ``hashlib.scrypt`` hash (n=2**14, r=8, p=1), compared with
``hmac.compare_digest``. After ``MAX_PIN_ATTEMPTS`` (5) wrong PINs in a row the profile is locked for
``LOCKOUT_SECONDS`` (5 min); each further lockout in a row doubles it, up to a day. While locked, even
the right PIN is refused (:class:`casl.errors.ProfileLocked` says until when). The counters live in
the database, so they survive restarts; a right PIN resets them.

**Labels and rewards of** :meth:`ProfileStore.dataset` **(the rule the fit sees).**

1. *No ranking set and every successful run carries its own reward* (an imported dataset): every run
   keeps the label and reward it came with; a failure without one gets ``r_f``.
2. *Otherwise* :func:`casl.rewards.ranking_rewards`: failures get ``r_f``; successful runs are ordered
   by the user's ranking (:meth:`ProfileStore.set_ranking`) or ratings
   (:meth:`ProfileStore.set_ratings`). **A successful run the user has not ranked** is placed by its
   minimum clearance: before ranked group ``p``, where ``p`` is the number of ranked groups whose mean
   clearance is below the run's own (unranked runs among themselves by clearance; an unknown
   clearance counts as the lowest). It is ``semisafe`` if it lands before the user's "comfortable
   from" threshold. With no ranking at all every successful run is ordered by clearance and ``safe``.

A run is a failure if it was given the label ``failure`` or, recorded without a label, its outcome is
one of :data:`FAILURE_OUTCOMES` (``collision``, ``failure``).
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import hmac
import json
import math
import os
import re
import secrets
import sqlite3
import sys
import threading
import time
import unicodedata
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from sqlite_utils import Database
from sqlite_utils.migrations import Migrations

from casl.demonstrations import Dataset, Demonstration, Label
from casl.dynamics import DYNAMICS, make_dynamics
from casl.errors import (
    InvalidConfig,
    InvalidDemonstration,
    InvalidProfileName,
    PinRequired,
    ProfileExists,
    ProfileLocked,
    ProfileNotFound,
    RunNotFound,
    SessionNotFound,
    StorageError,
    WrongPin,
)
from casl.model import SafetyModel
from casl.rewards import RewardConfig, ranking_rewards

if TYPE_CHECKING:
    from casl.learner import FitConfig, FitResult

__all__ = [
    "FAILURE_OUTCOMES",
    "LOCKOUT_SECONDS",
    "MAX_PIN_ATTEMPTS",
    "ProfileInfo",
    "ProfileStore",
    "Ranking",
    "RankingChange",
    "Store",
    "StoredModel",
    "StoredRun",
    "default_db_path",
    "validate_profile_name",
]

FAILURE_OUTCOMES = frozenset({"collision", "failure"})
MAX_PIN_ATTEMPTS = 5
LOCKOUT_SECONDS = 300.0
MAX_LOCKOUT_SECONDS = 86_400.0
NAME_MAX = 40
PIN_MIN, PIN_MAX = 4, 64
BUSY_TIMEOUT_S = 30.0
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}
_INT64 = 2**63 - 1
_TOKEN = re.compile(r"[A-Za-z0-9_.-]{1,64}")  # worlds and outcomes
_F8 = np.dtype("<f8")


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
        raise InvalidProfileName(f"a profile name needs 1 to {NAME_MAX} characters, got {len(name)}")
    bad = next((c for c in name if not (c.isalnum() or c in " _.-")), None)
    if bad is not None:
        raise InvalidProfileName(
            f"a profile name may hold letters, digits, spaces and _ . - only; {bad!r} is not allowed"
        )
    if not name[0].isalnum() or name[-1] == " ":
        raise InvalidProfileName("a profile name must start with a letter or digit and not end in a space")
    return name


def _short(value: object, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters: hostile input never floods a message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _name_key(name: str) -> str:
    return name.casefold()


def _token(value: object, what: str) -> str:
    if not isinstance(value, str) or not _TOKEN.fullmatch(value):
        raise InvalidConfig(f"{what} must be 1 to 64 of A-Z a-z 0-9 _ . -, got {_short(value)}")
    return value


def _text(value: object, what: str) -> str:
    if not isinstance(value, str) or not 1 <= len(value) <= 64 or not value.isprintable():
        raise InvalidConfig(f"{what} must be 1 to 64 printable characters, got {_short(value)}")
    return value


def _check_pin(pin: object) -> str:
    if not isinstance(pin, str) or not PIN_MIN <= len(pin) <= PIN_MAX or not pin.isprintable():
        raise InvalidConfig(f"a PIN must be {PIN_MIN} to {PIN_MAX} printable characters")
    return pin


def _hash_pin(pin: str, salt: bytes | None = None, n: int = _SCRYPT["n"], r: int = _SCRYPT["r"],
              p: int = _SCRYPT["p"]) -> str:
    salt = salt if salt is not None else secrets.token_bytes(16)
    digest = hashlib.scrypt(pin.encode(), salt=salt, n=n, r=r, p=p, dklen=32, maxmem=64 * 2**20)
    b64 = base64.b64encode
    return f"scrypt${n}${r}${p}${b64(salt).decode()}${b64(digest).decode()}"


def _pin_matches(pin: str, stored: str) -> bool:
    try:
        scheme, n, r, p, salt, digest = stored.split("$")
        if scheme != "scrypt":
            raise ValueError(scheme)
        candidate = _hash_pin(pin, base64.b64decode(salt), int(n), int(r), int(p))
    except ValueError as exc:
        raise StorageError("the stored PIN hash is unreadable; reset the PIN") from exc
    return hmac.compare_digest(candidate.rsplit("$", 1)[1].encode(), digest.encode())


def _json(value: Any, what: str) -> str:
    try:
        return json.dumps(value, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise InvalidConfig(f"{what} must be JSON data with finite numbers: {exc}") from exc


def _finite_or_none(value: object, what: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InvalidConfig(f"{what} must be a number, got {type(value).__name__}")
    if not math.isfinite(float(value)):
        raise InvalidConfig(f"{what} must be finite, got {value}")
    return float(value)


def _int64(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or abs(int(value)) > _INT64:
        raise InvalidConfig(f"{what} must be an integer of at most 64 bits, got {_short(value)}")
    return int(value)


def _samples(value: ArrayLike, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=_F8)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidDemonstration("must be a 2-D array of numbers", field=what) from exc
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 1:
        raise InvalidDemonstration(f"must be (k >= 2, d >= 1), got shape {arr.shape}", field=what)
    if not np.all(np.isfinite(arr)):
        raise InvalidDemonstration("holds NaN or infinite values", field=what)
    return arr


def _decode(blob: bytes, k: int, d: int, run: str) -> np.ndarray:
    if len(blob) != k * d * _F8.itemsize:
        raise StorageError(f"run {run!r}: stored samples have {len(blob)} bytes, expected {k * d * 8}")
    return np.frombuffer(blob, dtype=_F8).reshape(k, d)


@dataclass(frozen=True)
class ProfileInfo:
    id: int
    name: str
    has_pin: bool
    created: str
    n_runs: int
    n_models: int
    locked_until: float | None  # seconds since the epoch, while a lockout lasts


@dataclass(frozen=True)
class StoredRun:
    """A stored run without its samples (:meth:`ProfileStore.samples` loads those).

    ``label``/``reward`` are the ones the run was given (imports), else None: the label the fit uses
    comes from :meth:`ProfileStore.dataset`. ``rank`` / ``rating`` are the user's."""

    id: int
    name: str
    session_id: int | None
    import_id: int | None
    world: str | None
    dynamics: str
    outcome: str | None
    failed: bool
    label: Label | None
    reward: float | None
    rank: int | None
    rating: int | None
    clearance: float | None  # minimum clearance to the obstacles [m]
    assist: bool | None  # whether the safety filter was on
    dt: float  # sample period [s]
    n_samples: int
    created: str
    metadata: dict[str, Any]


@dataclass(frozen=True)
class Ranking:
    """The ranking in force. ``order``: run-id groups from least to most safe; ``comfortable_from``:
    index in ``order`` of the first group the user is comfortable with (``kind == "order"``) or the
    lowest comfortable rating (``kind == "ratings"``); ``kind`` None: no ranking set."""

    kind: Literal["order", "ratings"] | None
    order: tuple[tuple[int, ...], ...]
    comfortable_from: int | None
    ratings: dict[int, int]


@dataclass(frozen=True)
class RankingChange:
    id: int
    created: str
    kind: Literal["order", "ratings", "cleared"]
    entries: Any  # list of id groups, or {"id": rating}
    comfortable_from: int | None


@dataclass(frozen=True)
class StoredModel:
    id: int
    created: str
    status: str
    config: dict[str, Any]
    build_time: float | None
    solve_time: float | None
    n_samples: int | None
    n_centers: int
    metrics: dict[str, Any]
    run_ids: tuple[int, ...]


# --- schema ---------------------------------------------------------------------------------

migrations = Migrations("casl")


@migrations()
def m001_initial(db: Database) -> None:
    statements = [
        """CREATE TABLE profiles (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            name TEXT NOT NULL,
            name_key TEXT NOT NULL UNIQUE,
            pin_hash TEXT,
            pin_failures INTEGER NOT NULL DEFAULT 0,
            pin_lockouts INTEGER NOT NULL DEFAULT 0,
            locked_until REAL,
            ranking_kind TEXT CHECK (ranking_kind IN ('order', 'ratings')),
            comfortable_from INTEGER,
            created TEXT NOT NULL)""",
        """CREATE TABLE sessions (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            profile_id INTEGER NOT NULL REFERENCES profiles(id) ON DELETE CASCADE,
            world TEXT NOT NULL,
            started TEXT NOT NULL,
            ended TEXT,
            UNIQUE (id, profile_id))""",
        """CREATE TABLE imports (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            profile_id INTEGER NOT NULL REFERENCES profiles(id) ON DELETE CASCADE,
            created TEXT NOT NULL,
            source TEXT,
            n_runs INTEGER NOT NULL,
            UNIQUE (id, profile_id))""",
        """CREATE TABLE demonstrations (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            profile_id INTEGER NOT NULL REFERENCES profiles(id) ON DELETE CASCADE,
            session_id INTEGER,
            import_id INTEGER,
            name TEXT NOT NULL,
            world TEXT,
            dynamics TEXT NOT NULL,
            dynamics_params TEXT NOT NULL DEFAULT '{}',
            outcome TEXT,
            failed INTEGER NOT NULL CHECK (failed IN (0, 1)),
            label TEXT CHECK (label IN ('safe', 'semisafe', 'failure')),
            reward REAL,
            rank INTEGER,
            rating INTEGER,
            clearance REAL,
            assist INTEGER CHECK (assist IN (0, 1)),
            dt REAL NOT NULL CHECK (dt > 0),
            n_samples INTEGER NOT NULL CHECK (n_samples >= 2),
            state_dim INTEGER NOT NULL,
            control_dim INTEGER NOT NULL,
            metadata TEXT NOT NULL DEFAULT '{}',
            extra TEXT NOT NULL DEFAULT '{}',
            created TEXT NOT NULL,
            UNIQUE (profile_id, name),
            FOREIGN KEY (session_id, profile_id) REFERENCES sessions(id, profile_id),
            FOREIGN KEY (import_id, profile_id) REFERENCES imports(id, profile_id))""",
        "CREATE INDEX demonstrations_session ON demonstrations(session_id, profile_id)",
        "CREATE INDEX demonstrations_import ON demonstrations(import_id, profile_id)",
        """CREATE TABLE samples (
            demonstration_id INTEGER PRIMARY KEY REFERENCES demonstrations(id) ON DELETE CASCADE,
            states BLOB NOT NULL,
            controls BLOB NOT NULL)""",
        """CREATE TABLE models (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            profile_id INTEGER NOT NULL REFERENCES profiles(id) ON DELETE CASCADE,
            created TEXT NOT NULL,
            status TEXT NOT NULL,
            config TEXT NOT NULL DEFAULT '{}',
            parameters TEXT NOT NULL,
            build_time REAL,
            solve_time REAL,
            n_samples INTEGER,
            n_centers INTEGER NOT NULL,
            metrics TEXT NOT NULL DEFAULT '{}',
            run_ids TEXT NOT NULL DEFAULT '[]')""",
        "CREATE INDEX models_profile ON models(profile_id, id)",
        """CREATE TABLE ranking_history (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            profile_id INTEGER NOT NULL REFERENCES profiles(id) ON DELETE CASCADE,
            created TEXT NOT NULL,
            kind TEXT NOT NULL CHECK (kind IN ('order', 'ratings', 'cleared')),
            entries TEXT NOT NULL,
            comfortable_from INTEGER)""",
        "CREATE INDEX ranking_history_profile ON ranking_history(profile_id, id)",
        "CREATE INDEX sessions_profile ON sessions(profile_id)",
        "CREATE INDEX imports_profile ON imports(profile_id)",
    ]
    for sql in statements:
        db.execute(sql)


# --- the store ------------------------------------------------------------------------------


class Store:
    """One SQLite file of profiles; safe to share between threads (see the module docstring).

    ``clock``: seconds since the epoch, for timestamps and PIN lockouts (tests inject a fake one).
    ``power_safe``: ``synchronous=FULL``, a commit survives a power cut (one fsync per write, 0.3 to
    4 ms here); False: ``NORMAL``, still atomic and safe against a killed process, but a power cut
    may lose the last commits.
    """

    def __init__(self, path: str | os.PathLike[str] | None = None, *,
                 clock: Callable[[], float] = time.time, busy_timeout: float = BUSY_TIMEOUT_S,
                 power_safe: bool = True):
        if path is not None and str(path) in ("", ":memory:"):
            raise InvalidConfig("the store needs a file: each thread opens its own connection")
        self.path = Path(path).expanduser() if path is not None else default_db_path()
        self.clock = clock
        self._busy_timeout = float(busy_timeout)
        self._synchronous = "FULL" if power_safe else "NORMAL"
        self._local = threading.local()
        self._connections: list[sqlite3.Connection] = []
        self._connections_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._closed = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"cannot create the folder of {str(self.path)!r}: {exc.strerror}") from exc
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

    # connections and transactions
    def _db(self) -> Database:
        db = getattr(self._local, "db", None)
        if db is not None:
            return db
        if self._closed:
            raise StorageError("the store is closed")
        try:
            conn = sqlite3.connect(self.path, timeout=self._busy_timeout, isolation_level=None,
                                   check_same_thread=False)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA foreign_keys=ON")
            conn.execute(f"PRAGMA synchronous={self._synchronous}")
            conn.execute(f"PRAGMA busy_timeout={int(self._busy_timeout * 1000)}")
        except sqlite3.Error as exc:
            raise StorageError(f"cannot open {str(self.path)!r}: {exc}") from exc
        db = Database(conn)
        self._local.db = db
        self._local.depth = 0
        with self._connections_lock:
            self._connections.append(conn)
        return db

    @contextlib.contextmanager
    def _write(self) -> Iterator[Database]:
        """One write transaction (nested calls become savepoints of the outer one)."""
        db = self._db()
        if self._local.depth:
            self._local.depth += 1
            try:
                with db.atomic():
                    yield db
            finally:
                self._local.depth -= 1
            return
        # Not db.atomic(): its deferred BEGIN takes the write lock only at the first write, and a
        # reader upgrading to a writer while another process writes gets SQLITE_BUSY at once,
        # without the busy timeout. BEGIN IMMEDIATE takes the lock up front and waits for it.
        with self._write_lock:
            try:
                db.conn.execute("BEGIN IMMEDIATE")
            except sqlite3.OperationalError as exc:
                raise StorageError(f"the database stayed busy for {self._busy_timeout:g} s "
                                   f"(another program writing?): {exc}") from exc
            self._local.depth = 1
            try:
                yield db
                db.conn.execute("COMMIT")
            except BaseException:
                if db.conn.in_transaction:
                    db.conn.execute("ROLLBACK")
                raise
            finally:
                self._local.depth = 0

    @contextlib.contextmanager
    def _read(self) -> Iterator[Database]:
        """One consistent snapshot for a multi-query read (inside a write: that transaction)."""
        db = self._db()
        if db.conn.in_transaction:
            yield db
            return
        db.conn.execute("BEGIN")
        try:
            yield db
        finally:
            if db.conn.in_transaction:
                db.conn.execute("COMMIT")

    def now(self) -> str:
        return datetime.fromtimestamp(self.clock(), UTC).isoformat(timespec="milliseconds")

    def close(self) -> None:
        """Close every thread's connection; the store is unusable afterwards."""
        self._closed = True
        with self._connections_lock:
            for conn in self._connections:
                with contextlib.suppress(sqlite3.Error):
                    conn.close()
            self._connections.clear()
        self._local = threading.local()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``'s verdict: ``"ok"`` for an intact file."""
        rows = self._db().execute("PRAGMA integrity_check").fetchall()
        return "\n".join(str(r[0]) for r in rows)

    # profiles
    def _profile_row(self, db: Database, name: object) -> dict[str, Any]:
        name = validate_profile_name(name)
        rows = list(db.query("SELECT * FROM profiles WHERE name_key = ?", [_name_key(name)]))
        if not rows:
            raise ProfileNotFound(f"no profile called {name!r}; create it with `casl profiles create`",
                                  name=name)
        return rows[0]

    def create_profile(self, name: str, pin: str | None = None) -> ProfileInfo:
        """A new profile; :class:`ProfileExists` if the name is taken (letter case ignored)."""
        name = validate_profile_name(name)
        pin_hash = _hash_pin(_check_pin(pin)) if pin is not None else None
        with self._write() as db:
            if list(db.query("SELECT 1 FROM profiles WHERE name_key = ?", [_name_key(name)])):
                raise ProfileExists(f"a profile called {name!r} exists already", name=name)
            db.execute("INSERT INTO profiles (name, name_key, pin_hash, created) VALUES (?, ?, ?, ?)",
                       [name, _name_key(name), pin_hash, self.now()])
        return self.profile_info(name)

    _INFO_SQL = """SELECT p.id, p.name, p.pin_hash IS NOT NULL AS has_pin, p.created, p.locked_until,
        (SELECT count(*) FROM demonstrations d WHERE d.profile_id = p.id) AS n_runs,
        (SELECT count(*) FROM models m WHERE m.profile_id = p.id) AS n_models FROM profiles p"""

    def _info(self, row: dict[str, Any]) -> ProfileInfo:
        until = row["locked_until"]
        return ProfileInfo(id=row["id"], name=row["name"], has_pin=bool(row["has_pin"]),
                           created=row["created"], n_runs=row["n_runs"], n_models=row["n_models"],
                           locked_until=until if until is not None and until > self.clock() else None)

    def list_profiles(self) -> list[ProfileInfo]:
        """Every profile, by name."""
        rows = self._db().query(self._INFO_SQL + " ORDER BY p.name_key")
        return [self._info(r) for r in rows]

    def profile_info(self, name: str) -> ProfileInfo:
        key = _name_key(validate_profile_name(name))
        rows = list(self._db().query(self._INFO_SQL + " WHERE p.name_key = ?", [key]))
        if not rows:
            raise ProfileNotFound(f"no profile called {name!r}; create it with `casl profiles create`",
                                  name=name)
        return self._info(rows[0])

    def _authenticate(self, db: Database, name: str, pin: str | None) -> dict[str, Any]:
        """The profile row if ``pin`` opens it; counts wrong PINs (call inside a write)."""
        row = self._profile_row(db, name)
        if row["pin_hash"] is None:
            return row
        now = self.clock()
        if row["locked_until"] is not None and row["locked_until"] > now:
            raise ProfileLocked(row["name"], row["locked_until"], now)
        if pin is None:
            raise PinRequired(f"profile {row['name']!r} needs its PIN")
        if not isinstance(pin, str) or len(pin) > PIN_MAX or not _pin_matches(pin, row["pin_hash"]):
            failures = row["pin_failures"] + 1
            if failures >= MAX_PIN_ATTEMPTS:
                lockout = min(LOCKOUT_SECONDS * 2 ** row["pin_lockouts"], MAX_LOCKOUT_SECONDS)
                db.execute("UPDATE profiles SET pin_failures = 0, pin_lockouts = pin_lockouts + 1, "
                           "locked_until = ? WHERE id = ?", [now + lockout, row["id"]])
                raise ProfileLocked(row["name"], now + lockout, now, after_wrong_pin=True)
            db.execute("UPDATE profiles SET pin_failures = ? WHERE id = ?", [failures, row["id"]])
            left = MAX_PIN_ATTEMPTS - failures
            raise WrongPin(f"wrong PIN for profile {row['name']!r}; {left} more "
                           f"{'try' if left == 1 else 'tries'} before it locks")
        if row["pin_failures"] or row["pin_lockouts"] or row["locked_until"] is not None:
            db.execute("UPDATE profiles SET pin_failures = 0, pin_lockouts = 0, locked_until = NULL "
                       "WHERE id = ?", [row["id"]])
        return row

    def _checked(self, name: str, pin: str | None, *, delete: bool = False) -> dict[str, Any]:
        """Authenticate (and delete) in one transaction that commits the wrong-PIN counters even
        when it refuses."""
        failure: StorageError | None = None
        with self._write() as db:
            try:
                row = self._authenticate(db, name, pin)
            except (WrongPin, ProfileLocked) as exc:
                failure = exc  # commit the counters, then raise
            else:
                if delete:
                    db.execute("DELETE FROM profiles WHERE id = ?", [row["id"]])
        if failure is not None:
            raise failure
        return row

    def open_profile(self, name: str, pin: str | None = None) -> ProfileStore:
        """A handle on one profile's data; :class:`WrongPin`/:class:`PinRequired`/
        :class:`ProfileLocked` if its PIN does not open it."""
        row = self._checked(name, pin)
        return ProfileStore(self, row["id"], row["name"], _opened=_OPENED)

    def delete_profile(self, name: str, pin: str | None = None) -> None:
        """Delete a profile and everything it owns (its PIN is checked as by :meth:`open_profile`)."""
        self._checked(name, pin, delete=True)


# --- one profile ----------------------------------------------------------------------------

_OPENED = object()  # only Store.open_profile makes ProfileStore handles
_RUN_COLUMNS = ("id, name, session_id, import_id, world, dynamics, dynamics_params, outcome, failed, "
                "label, reward, rank, rating, clearance, assist, dt, n_samples, state_dim, "
                "control_dim, metadata, extra, created")


def _run_from_row(row: Mapping[str, Any]) -> StoredRun:
    return StoredRun(
        id=row["id"], name=row["name"], session_id=row["session_id"], import_id=row["import_id"],
        world=row["world"], dynamics=row["dynamics"], outcome=row["outcome"],
        failed=bool(row["failed"]), label=row["label"], reward=row["reward"], rank=row["rank"],
        rating=row["rating"], clearance=row["clearance"],
        assist=None if row["assist"] is None else bool(row["assist"]), dt=row["dt"],
        n_samples=row["n_samples"], created=row["created"], metadata=json.loads(row["metadata"]),
    )


def _model_from_row(row: Mapping[str, Any]) -> StoredModel:
    return StoredModel(
        id=row["id"], created=row["created"], status=row["status"], config=json.loads(row["config"]),
        build_time=row["build_time"], solve_time=row["solve_time"], n_samples=row["n_samples"],
        n_centers=row["n_centers"], metrics=json.loads(row["metrics"]),
        run_ids=tuple(json.loads(row["run_ids"])),
    )


def _dynamics_of(dynamics: str | None, n: int, m: int) -> str:
    if dynamics is None:
        fits = [name for name, cls in DYNAMICS.items() if (cls.state_dim, cls.control_dim) == (n, m)]
        if len(fits) != 1:
            raise InvalidDemonstration(f"no single dynamics model has {n} states and {m} controls; "
                                       f"pass dynamics= one of {sorted(DYNAMICS)}", field="dynamics")
        return fits[0]
    if dynamics not in DYNAMICS:
        raise InvalidDemonstration(f"unknown dynamics {_short(dynamics)}; expected one of {sorted(DYNAMICS)}",
                                   field="dynamics")
    cls = DYNAMICS[dynamics]
    if (cls.state_dim, cls.control_dim) != (n, m):
        raise InvalidDemonstration(f"{dynamics} needs {cls.state_dim} states and {cls.control_dim} "
                                   f"controls, got {n} and {m}", field="states")
    return dynamics


class ProfileStore:
    """Every read and write of one profile (made by :meth:`Store.open_profile`; thread-safe)."""

    def __init__(self, store: Store, profile_id: int, name: str, *, _opened: object = None):
        if _opened is not _OPENED:
            raise TypeError("a ProfileStore comes from Store.open_profile(name, pin)")
        self._store = store
        self.id = profile_id
        self.name = name

    def __repr__(self) -> str:
        return f"ProfileStore(name={self.name!r})"

    def _alive(self, db: Database) -> dict[str, Any]:
        rows = list(db.query("SELECT * FROM profiles WHERE id = ?", [self.id]))
        if not rows:
            raise ProfileNotFound(f"profile {self.name!r} has been deleted", name=self.name)
        return rows[0]

    # sessions
    def start_session(self, world: str) -> int:
        """A new driving session in ``world``; returns its id."""
        world = _token(world, "world")
        with self._store._write() as db:
            self._alive(db)
            cursor = db.execute("INSERT INTO sessions (profile_id, world, started) VALUES (?, ?, ?)",
                                [self.id, world, self._store.now()])
            return int(cursor.lastrowid)

    def end_session(self, session_id: int) -> None:
        """Mark a session ended (again: no change)."""
        with self._store._write() as db:
            self._session(db, session_id)
            db.execute("UPDATE sessions SET ended = coalesce(ended, ?) WHERE id = ? AND profile_id = ?",
                       [self._store.now(), session_id, self.id])

    def sessions(self) -> list[dict[str, Any]]:
        """``{"id", "world", "started", "ended", "n_runs"}`` of every session, oldest first."""
        return list(self._store._db().query(
            "SELECT s.id, s.world, s.started, s.ended, (SELECT count(*) FROM demonstrations d "
            "WHERE d.session_id = s.id AND d.profile_id = s.profile_id) AS n_runs "
            "FROM sessions s WHERE s.profile_id = ? ORDER BY s.id", [self.id]))

    def _session(self, db: Database, session_id: object) -> dict[str, Any]:
        sid = _int64(session_id, "session_id")
        rows = list(db.query("SELECT * FROM sessions WHERE id = ? AND profile_id = ?", [sid, self.id]))
        if not rows:
            raise SessionNotFound(f"profile {self.name!r} has no session {sid}")
        return rows[0]

    # runs
    def add_run(
        self,
        run: Demonstration | tuple[ArrayLike, ArrayLike],
        *,
        outcome: str | None = None,
        session_id: int | None = None,
        world: str | None = None,
        assist: bool | None = None,
        dt: float | None = None,
        clearance: float | None = None,
        dynamics: str | None = None,
        dynamics_params: Mapping[str, Any] | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> StoredRun:
        """Store one run, samples and all, in one transaction.

        ``run`` is a :class:`casl.Demonstration` (its id, label, reward, dt, outcome and metadata are
        kept) or ``(states (k, n), controls (k, m))``, which needs ``outcome`` and ``dt`` [s].
        ``world`` defaults to the session's; ``clearance`` is the run's minimum distance to the
        obstacles [m]; ``dynamics`` defaults to the one model whose dimensions match.
        """
        with self._store._write() as db:
            record = self._prepare(db, run, outcome=outcome, session_id=session_id, world=world,
                                   assist=assist, dt=dt, clearance=clearance, dynamics=dynamics,
                                   dynamics_params=dynamics_params, metadata=metadata)
            return self._insert(db, record)

    def _prepare(self, db: Database, run: Demonstration | tuple[ArrayLike, ArrayLike], *,
                 outcome: str | None, session_id: int | None, world: str | None,
                 assist: bool | None, dt: float | None, clearance: float | None,
                 dynamics: str | None, dynamics_params: Mapping[str, Any] | None,
                 metadata: Mapping[str, Any] | None, import_id: int | None = None,
                 keep_rank: bool = True) -> dict[str, Any]:
        """The row of one run, every field checked; errors name the run and the field."""
        name = label = reward = rank = None
        extra: dict[str, Any] = {}
        if isinstance(run, Demonstration):
            states, controls = run.states, run.controls
            name, label, reward, rank = run.id, run.label, run.reward, run.rank
            outcome = outcome if outcome is not None else run.outcome
            dt = dt if dt is not None else run.dt
            metadata = {**run.metadata, **(metadata or {})}
            extra = dict(run.model_extra or {})  # world, clearance, assist fill their columns
            world = world if world is not None else extra.pop("world", None)
            assist = assist if assist is not None else extra.pop("assist", None)
            clearance = clearance if clearance is not None else extra.pop("clearance", None)
        elif isinstance(run, tuple | list) and len(run) == 2:
            states, controls = _samples(run[0], "states"), _samples(run[1], "controls")
            if states.shape[0] != controls.shape[0]:
                raise InvalidDemonstration(f"{controls.shape[0]} controls for {states.shape[0]} "
                                           "states", field="controls")
            if outcome is None:
                raise InvalidDemonstration("a run given as arrays needs its outcome (e.g. 'success')",
                                           field="outcome")
        else:
            raise InvalidConfig("run must be a casl.Demonstration or a (states, controls) pair")

        def check(field: str, fn: Callable[..., Any], *args: Any) -> Any:
            try:
                return fn(*args)
            except InvalidConfig as exc:
                raise InvalidDemonstration(str(exc), demonstration=name, field=field) from None

        if outcome is not None:
            outcome = check("outcome", _text, outcome, "outcome")
        if dt is None:
            raise InvalidDemonstration("the sample period [s] is required", demonstration=name, field="dt")
        dt = check("dt", _finite_or_none, dt, "dt")
        if dt <= 0:
            raise InvalidDemonstration(f"must be positive, got {dt}", demonstration=name, field="dt")
        clearance = check("clearance", _finite_or_none, clearance, "clearance")
        if assist is not None and not isinstance(assist, bool | np.bool_):
            raise InvalidDemonstration(f"must be true or false, got {_short(assist)}", demonstration=name,
                                       field="assist")
        if rank is not None:
            rank = check("rank", _int64, rank, "rank")
        meta_json = check("metadata", _json, dict(metadata or {}), "metadata")
        extra_json = check("extra", _json, extra, "extra fields")
        params = dict(dynamics_params or {})
        params_json = check("dynamics_params", _json, params, "dynamics_params")
        try:
            dyn = _dynamics_of(dynamics, states.shape[1], controls.shape[1])
            make_dynamics(dyn, **params)
        except InvalidDemonstration as exc:
            raise InvalidDemonstration(str(exc).split(": ", 1)[-1], demonstration=name,
                                       field=exc.field) from None
        except (TypeError, ValueError) as exc:
            raise InvalidDemonstration(str(exc), demonstration=name, field="dynamics_params") from None
        if world is not None:
            world = check("world", _token, world, "world")
        if session_id is not None:
            session = self._session(db, session_id)
            if world is not None and world != session["world"]:
                raise InvalidDemonstration(f"{world!r} differs from session {session_id}'s "
                                           f"{session['world']!r}", demonstration=name, field="world")
            world = session["world"]
        failed = label == "failure" if label is not None else outcome in FAILURE_OUTCOMES
        return {
            "profile_id": self.id, "session_id": session_id, "import_id": import_id, "name": name,
            "world": world, "dynamics": dyn, "dynamics_params": params_json, "outcome": outcome,
            "failed": int(failed), "label": label, "reward": reward,
            "rank": rank if keep_rank else None, "clearance": clearance,
            "assist": None if assist is None else int(bool(assist)), "dt": dt,
            "n_samples": states.shape[0], "state_dim": states.shape[1],
            "control_dim": controls.shape[1], "metadata": meta_json, "extra": extra_json,
            "created": self._store.now(),
            "_states": np.ascontiguousarray(states, dtype=_F8).tobytes(),
            "_controls": np.ascontiguousarray(controls, dtype=_F8).tobytes(),
        }

    def _insert(self, db: Database, record: dict[str, Any]) -> StoredRun:
        self._alive(db)
        states, controls = record.pop("_states"), record.pop("_controls")
        given = record["name"]
        if given is not None and list(db.query(
                "SELECT 1 FROM demonstrations WHERE profile_id = ? AND name = ?", [self.id, given])):
            raise InvalidDemonstration(f"profile {self.name!r} already holds a run with this id; "
                                       "delete it or rename the run", demonstration=given, field="id")
        record["name"] = given if given is not None else f"new-{secrets.token_hex(8)}"
        columns = ", ".join(record)
        marks = ", ".join("?" for _ in record)
        cursor = db.execute(f"INSERT INTO demonstrations ({columns}) VALUES ({marks})", list(record.values()))
        run_id = int(cursor.lastrowid)
        if given is None:
            name, n = f"run-{run_id}", 1
            while list(db.query("SELECT 1 FROM demonstrations WHERE profile_id = ? AND name = ?",
                                [self.id, name])):
                name, n = f"run-{run_id}.{n}", n + 1
            db.execute("UPDATE demonstrations SET name = ? WHERE id = ?", [name, run_id])
        db.execute("INSERT INTO samples (demonstration_id, states, controls) VALUES (?, ?, ?)",
                   [run_id, states, controls])
        return self._run(db, run_id)

    def _run(self, db: Database, run_id: object) -> StoredRun:
        rid = _int64(run_id, "run id")
        rows = list(db.query(f"SELECT {_RUN_COLUMNS} FROM demonstrations WHERE id = ? AND profile_id = ?",
                             [rid, self.id]))
        if not rows:
            raise RunNotFound(f"profile {self.name!r} has no run {rid}")
        return _run_from_row(rows[0])

    def run(self, run_id: int) -> StoredRun:
        return self._run(self._store._db(), run_id)

    def runs(self, world: str | None = None) -> list[StoredRun]:
        """This profile's runs (optionally of one world), oldest first, without samples."""
        sql = f"SELECT {_RUN_COLUMNS} FROM demonstrations WHERE profile_id = ?"
        params: list[Any] = [self.id]
        if world is not None:
            sql += " AND world = ?"
            params.append(_token(world, "world"))
        return [_run_from_row(r) for r in self._store._db().query(sql + " ORDER BY id", params)]

    def samples(self, run_id: int) -> tuple[np.ndarray, np.ndarray]:
        """``(states (k, n), controls (k, m))`` of one run, read-only float64 arrays."""
        rid = _int64(run_id, "run id")
        rows = list(self._store._db().query(
            "SELECT d.name, d.n_samples, d.state_dim, d.control_dim, s.states, s.controls "
            "FROM demonstrations d JOIN samples s ON s.demonstration_id = d.id "
            "WHERE d.id = ? AND d.profile_id = ?", [rid, self.id]))
        if not rows:
            raise RunNotFound(f"profile {self.name!r} has no run {rid}")
        r = rows[0]
        return (_decode(r["states"], r["n_samples"], r["state_dim"], r["name"]),
                _decode(r["controls"], r["n_samples"], r["control_dim"], r["name"]))

    def delete_run(self, run_id: int) -> None:
        """Delete one run and its samples (the ranking keeps the other runs' order)."""
        rid = _int64(run_id, "run id")
        with self._store._write() as db:
            if db.execute("DELETE FROM demonstrations WHERE id = ? AND profile_id = ?",
                          [rid, self.id]).rowcount != 1:
                raise RunNotFound(f"profile {self.name!r} has no run {rid}")

    # rankings
    def _rankable(self, db: Database, ids: Sequence[object]) -> list[int]:
        runs = {r["id"]: r["failed"] for r in db.query(
            "SELECT id, failed FROM demonstrations WHERE profile_id = ?", [self.id])}
        out = []
        for run_id in ids:
            rid = _int64(run_id, "run id")
            if rid not in runs:
                raise RunNotFound(f"profile {self.name!r} has no run {rid}")
            if runs[rid]:
                raise InvalidConfig(f"run {rid} failed: only successful runs are ranked")
            out.append(rid)
        if len(set(out)) != len(out):
            raise InvalidConfig("a run appears twice in the ranking")
        return out

    def _record_ranking(self, db: Database, kind: str, entries: Any, comfortable_from: int | None) -> None:
        db.execute("UPDATE profiles SET ranking_kind = ?, comfortable_from = ? WHERE id = ?",
                   [None if kind == "cleared" else kind, comfortable_from, self.id])
        db.execute("INSERT INTO ranking_history (profile_id, created, kind, entries, comfortable_from) "
                   "VALUES (?, ?, ?, ?, ?)",
                   [self.id, self._store.now(), kind, json.dumps(entries), comfortable_from])

    def set_ranking(self, order: Sequence[int | Sequence[int]], comfortable_from: int | None = None) -> None:
        """The user's order of successful runs, least safe first; an entry may be a group of run ids
        felt equal. Groups before index ``comfortable_from`` are semisafe (None or 0: all safe).
        Runs left out are placed by clearance (module docstring). Replaces ratings."""
        if isinstance(order, str | bytes) or not isinstance(order, Sequence):
            raise InvalidConfig("order must be a list of run ids or of groups of run ids")
        groups = [[g] if isinstance(g, int | np.integer) else list(g) for g in order]
        if any(not g for g in groups):
            raise InvalidConfig("a ranking group is empty")
        if comfortable_from is not None:
            comfortable_from = _int64(comfortable_from, "comfortable_from")
            if not 0 <= comfortable_from <= len(groups):
                raise InvalidConfig(f"comfortable_from must lie in 0..{len(groups)}, got {comfortable_from}")
        with self._store._write() as db:
            self._alive(db)
            flat = self._rankable(db, [i for g in groups for i in g])
            it = iter(flat)
            groups = [[next(it) for _ in g] for g in groups]
            db.execute("UPDATE demonstrations SET rank = NULL, rating = NULL WHERE profile_id = ?", [self.id])
            db.conn.executemany("UPDATE demonstrations SET rank = ? WHERE id = ? AND profile_id = ?",
                                [(index, rid, self.id) for index, g in enumerate(groups) for rid in g])
            self._record_ranking(db, "order", groups, comfortable_from)

    def set_ratings(self, ratings: Mapping[int, int], comfortable_from: int) -> None:
        """Ratings of successful runs (higher = felt safer, equal = tie); runs rated below
        ``comfortable_from`` are semisafe. Runs left out are placed by clearance. Replaces the order."""
        if not isinstance(ratings, Mapping):
            raise InvalidConfig("ratings must map run ids to integer ratings")
        threshold = _int64(comfortable_from, "comfortable_from")
        values = {_int64(k, "run id"): _int64(v, "rating") for k, v in ratings.items()}
        with self._store._write() as db:
            self._alive(db)
            self._rankable(db, list(values))
            db.execute("UPDATE demonstrations SET rank = NULL, rating = NULL WHERE profile_id = ?", [self.id])
            db.conn.executemany("UPDATE demonstrations SET rating = ? WHERE id = ? AND profile_id = ?",
                                [(v, k, self.id) for k, v in values.items()])
            self._record_ranking(db, "ratings", {str(k): v for k, v in values.items()}, threshold)

    def clear_ranking(self) -> None:
        """Forget the ranking (kept in the history); runs fall back to the default order."""
        with self._store._write() as db:
            self._alive(db)
            db.execute("UPDATE demonstrations SET rank = NULL, rating = NULL WHERE profile_id = ?", [self.id])
            self._record_ranking(db, "cleared", [], None)

    def ranking(self) -> Ranking:
        with self._store._read() as db:
            return self._ranking(db, self._alive(db))

    def _ranking(self, db: Database, profile: Mapping[str, Any]) -> Ranking:
        kind = profile["ranking_kind"]
        if kind is None:
            return Ranking(None, (), None, {})
        column = "rank" if kind == "order" else "rating"
        rows = list(db.query(f"SELECT id, {column} AS v FROM demonstrations WHERE profile_id = ? "
                             f"AND {column} IS NOT NULL AND failed = 0 ORDER BY {column}, id", [self.id]))
        levels = sorted({r["v"] for r in rows})
        order = tuple(tuple(r["id"] for r in rows if r["v"] == level) for level in levels)
        threshold = profile["comfortable_from"]
        if kind == "order":  # a deleted run may have emptied a group: count the groups left before it
            split = None if threshold is None else sum(1 for level in levels if level < threshold)
            return Ranking("order", order, split, {})
        return Ranking("ratings", order, threshold, {r["id"]: r["v"] for r in rows})

    def ranking_history(self) -> list[RankingChange]:
        rows = self._store._db().query(
            "SELECT * FROM ranking_history WHERE profile_id = ? ORDER BY id", [self.id])
        return [RankingChange(r["id"], r["created"], r["kind"], json.loads(r["entries"]),
                              r["comfortable_from"]) for r in rows]

    # datasets
    def dataset(self, world: str | None = None, *, rewards: RewardConfig | None = None) -> Dataset:
        """The runs as a :class:`casl.Dataset`, labelled by the rule in the module docstring."""
        return self.dataset_with_run_ids(world, rewards=rewards)[0]

    def dataset_with_run_ids(self, world: str | None = None, *, rewards: RewardConfig | None = None
                             ) -> tuple[Dataset, tuple[int, ...]]:
        """:meth:`dataset` and the ids of its runs, in its order, read in one snapshot (for
        ``save_model(..., run_ids=...)`` after a fit elsewhere)."""
        cfg = rewards or RewardConfig()
        sql = (f"SELECT {', '.join('d.' + c.strip() for c in _RUN_COLUMNS.split(','))}, s.states, "
               "s.controls FROM demonstrations d JOIN samples s ON s.demonstration_id = d.id "
               "WHERE d.profile_id = ?")
        params: list[Any] = [self.id]
        if world is not None:
            sql += " AND d.world = ?"
            params.append(_token(world, "world"))
        with self._store._read() as db:
            profile = self._alive(db)
            rows = list(db.query(sql + " ORDER BY d.id", params))
            ranking = self._ranking(db, profile)
        if not rows:
            return Dataset(dt=0.1, demonstrations=[]), ()
        first = rows[0]
        for r in rows:
            if (r["dynamics"], r["dynamics_params"]) != (first["dynamics"], first["dynamics_params"]):
                raise InvalidDemonstration(
                    f"uses {r['dynamics']} {r['dynamics_params']} but run {first['name']!r} "
                    f"{first['dynamics']} {first['dynamics_params']}; pick one world", demonstration=r["name"],
                    field="dynamics")
        dt = Counter(r["dt"] for r in rows).most_common(1)[0][0]  # the commonest; others per run
        labels = self._labels(rows, ranking, cfg)
        position = {i: index for index, g in enumerate(ranking.order) for i in g}
        demos = []
        for r in rows:
            label, reward = labels[r["id"]]
            extras = json.loads(r["extra"])
            for key in ("world", "clearance"):
                if r[key] is not None:
                    extras[key] = r[key]
            if r["assist"] is not None:
                extras["assist"] = bool(r["assist"])
            rank = position.get(r["id"]) if ranking.kind is not None else r["rank"]
            demos.append(Demonstration(
                id=r["name"], label=label, reward=reward,
                states=_decode(r["states"], r["n_samples"], r["state_dim"], r["name"]),
                controls=_decode(r["controls"], r["n_samples"], r["control_dim"], r["name"]),
                dt=None if r["dt"] == dt else r["dt"], rank=rank, outcome=r["outcome"], metadata=json.loads(r["metadata"]),
                **extras))
        dataset = Dataset(dynamics=first["dynamics"], dynamics_params=json.loads(first["dynamics_params"]),
                          dt=dt, demonstrations=demos)
        return dataset, tuple(r["id"] for r in rows)

    @staticmethod
    def _labels(rows: list[dict[str, Any]], ranking: Ranking, cfg: RewardConfig) -> dict[int, tuple[Label, float]]:
        successes = [r for r in rows if not r["failed"]]
        if ranking.kind is None and all(r["reward"] is not None for r in successes):
            return {r["id"]: (r["label"], r["reward"]) if r["reward"] is not None else ("failure", cfg.r_f)
                    for r in rows}
        present = {r["id"]: r for r in successes}
        groups = [[i for i in g if i in present] for g in ranking.order]
        if ranking.kind == "ratings":
            levels = sorted({ranking.ratings[g[0]] for g in groups if g})
            split = sum(1 for level in levels if level < (ranking.comfortable_from or 0))
        else:
            split = ranking.comfortable_from or 0
        kept = [(index < split, g) for index, g in enumerate(groups) if g]
        split = sum(1 for semisafe, _ in kept if semisafe)
        groups = [g for _, g in kept]

        def clearance(run_id: int) -> float:
            c = present[run_id]["clearance"]
            return -math.inf if c is None else c

        ranked = {i for g in groups for i in g}
        means = [float(np.mean([clearance(i) for i in g])) for g in groups]
        unranked = sorted((i for i in present if i not in ranked), key=lambda i: (clearance(i), i))
        place = {i: sum(1 for m in means if m < clearance(i)) for i in unranked}
        merged: list[list[int]] = []
        merged_split = 0
        for index in range(len(groups) + 1):
            for i in unranked:
                if place[i] == index:
                    merged.append([i])
                    merged_split += index < split
            if index < len(groups):
                merged.append(groups[index])
                merged_split += index < split
        names = {r["id"]: str(r["id"]) for r in rows}
        given = ranking_rewards([[names[i] for i in g] for g in merged],
                                [names[r["id"]] for r in rows if r["failed"]],
                                comfortable_from=merged_split, config=cfg)
        return {r["id"]: (given[names[r["id"]]].label, given[names[r["id"]]].reward) for r in rows}

    def import_dataset(self, dataset: Dataset, *, source: str | None = None) -> list[StoredRun]:
        """Store every run of ``dataset`` in one transaction, or none of them: a run whose id this
        profile already holds, or whose fields do not fit, rejects the whole import. Extra fields
        ``world``, ``clearance`` and ``assist`` fill those columns; ranks are kept unless the profile
        has a ranking of its own."""
        if not isinstance(dataset, Dataset):
            raise InvalidConfig("import_dataset takes a casl.Dataset (see casl.load_dataset)")
        if source is not None and (not isinstance(source, str) or len(source) > 1000):
            raise InvalidConfig("source must be text of at most 1000 characters")
        names = [d.id for d in dataset.demonstrations]
        with self._store._write() as db:
            profile = self._alive(db)
            keep_rank = profile["ranking_kind"] is None
            clash = [n for n in names if list(db.query(
                "SELECT 1 FROM demonstrations WHERE profile_id = ? AND name = ?", [self.id, n]))]
            if clash:
                raise InvalidDemonstration(f"profile {self.name!r} already holds a run with this id "
                                           "(imported before?); nothing was imported",
                                           demonstration=clash[0], field="id")
            import_id = int(db.execute(
                "INSERT INTO imports (profile_id, created, source, n_runs) VALUES (?, ?, ?, ?)",
                [self.id, self._store.now(), source, len(names)]).lastrowid)
            return [self._insert(db, self._prepare(
                db, demo, outcome=None, session_id=None, world=None, assist=None,
                dt=dataset.dt_of(demo), clearance=None, dynamics=dataset.dynamics,
                dynamics_params=dataset.dynamics_params, metadata=None, import_id=import_id,
                keep_rank=keep_rank)) for demo in dataset.demonstrations]

    def export_dataset(self, path: str | os.PathLike[str] | None = None, *, world: str | None = None,
                       rewards: RewardConfig | None = None) -> Dataset:
        """:meth:`dataset`, written as ``casl.dataset/v1`` to ``path`` if given (atomically)."""
        dataset = self.dataset(world, rewards=rewards)
        if path is not None:
            _write_atomically(Path(path), json.dumps(dataset.to_json_dict()))
        return dataset

    # models
    def save_model(self, result: FitResult | SafetyModel, *, run_ids: Sequence[int] | None = None,
                   metrics: Mapping[str, Any] | None = None) -> StoredModel:
        """Store a fitted model (a :class:`casl.FitResult` or a bare :class:`casl.SafetyModel`)."""
        from casl.learner import FitResult

        if isinstance(result, FitResult):
            model = result.model
            row = {"status": result.status, "config": result.config.model_dump(mode="json"),
                   "build_time": result.build_time, "solve_time": result.solve_time,
                   "n_samples": result.n_samples,
                   "metrics": {"objective": result.objective, "n_constraints": result.n_constraints,
                               **result.credit.summary()}}
        elif isinstance(result, SafetyModel):
            model = result
            info = model.info.get("fit", {}) if isinstance(model.info.get("fit"), dict) else {}
            timings = info.get("timings", {}) if isinstance(info.get("timings"), dict) else {}
            row = {"status": str(info.get("status", "unknown")), "config": info.get("config", {}),
                   "build_time": _finite_or_none(timings.get("build_s"), "build time"),
                   "solve_time": _finite_or_none(timings.get("solve_s"), "solve time"),
                   "n_samples": info.get("samples") if isinstance(info.get("samples"), int) else None,
                   "metrics": {}}
        else:
            raise InvalidConfig("save_model takes a casl.FitResult or a casl.SafetyModel")
        row["metrics"] = {**row["metrics"], **dict(metrics or {})}
        ids = [_int64(i, "run id") for i in (run_ids or ())]
        values = [self.id, self._store.now(), row["status"], _json(row["config"], "config"),
                  _json(model.to_json_dict(), "model parameters"), row["build_time"], row["solve_time"],
                  row["n_samples"], int(model.centers.shape[0]), _json(row["metrics"], "metrics"),
                  json.dumps(ids)]
        with self._store._write() as db:
            self._alive(db)
            cursor = db.execute(
                "INSERT INTO models (profile_id, created, status, config, parameters, build_time, "
                "solve_time, n_samples, n_centers, metrics, run_ids) VALUES "
                "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", values)
            rows = list(db.query("SELECT * FROM models WHERE id = ?", [cursor.lastrowid]))
        return _model_from_row(rows[0])

    def fit(self, config: FitConfig | None = None, *, world: str | None = None,
            rewards: RewardConfig | None = None) -> tuple[FitResult, StoredModel]:
        """Fit ``h`` to :meth:`dataset` and store the model with the ids of the runs it saw.
        Raises :class:`casl.FitError` (nothing stored) if the program fails."""
        from casl.learner import fit

        dataset, run_ids = self.dataset_with_run_ids(world, rewards=rewards)
        result = fit(dataset, config)
        return result, self.save_model(result, run_ids=run_ids)

    def models(self) -> list[StoredModel]:
        """Every stored model of this profile, oldest first (without parameters)."""
        rows = self._store._db().query(
            "SELECT id, created, status, config, build_time, solve_time, n_samples, n_centers, "
            "metrics, run_ids FROM models WHERE profile_id = ? ORDER BY id", [self.id])
        return [_model_from_row(r) for r in rows]

    def model(self, model_id: int) -> SafetyModel:
        mid = _int64(model_id, "model id")
        rows = list(self._store._db().query(
            "SELECT parameters FROM models WHERE id = ? AND profile_id = ?", [mid, self.id]))
        if not rows:
            raise StorageError(f"profile {self.name!r} has no model {mid}")
        return SafetyModel.from_json_dict(json.loads(rows[0]["parameters"]))

    def export_model(self, path: str | os.PathLike[str]) -> SafetyModel:
        """Write the latest model as ``casl.model/v1`` to ``path`` (atomically); StorageError if
        there is none."""
        model = self.latest_model()
        if model is None:
            raise StorageError(f"profile {self.name!r} has no model yet; run `casl fit --profile "
                               f"{self.name}`")
        _write_atomically(Path(path), json.dumps(model.to_json_dict(), indent=1))
        return model

    def latest_model(self) -> SafetyModel | None:
        rows = list(self._store._db().query(
            "SELECT parameters FROM models WHERE profile_id = ? ORDER BY id DESC LIMIT 1", [self.id]))
        return SafetyModel.from_json_dict(json.loads(rows[0]["parameters"])) if rows else None

    # PIN
    def set_pin(self, pin: str | None) -> None:
        """Set, change (or with None remove) this profile's PIN; resets the lockout counters."""
        pin_hash = _hash_pin(_check_pin(pin)) if pin is not None else None
        with self._store._write() as db:
            self._alive(db)
            db.execute("UPDATE profiles SET pin_hash = ?, pin_failures = 0, pin_lockouts = 0, "
                       "locked_until = NULL WHERE id = ?", [pin_hash, self.id])


def _write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename: never a half file."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
