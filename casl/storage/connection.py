"""One SQLite connection per thread on one file, write transactions and read snapshots.

Every connection runs in WAL mode with foreign keys on, ``synchronous`` FULL (or NORMAL) and a busy
timeout. Writers of one process take turns on a lock and open their transaction with
``BEGIN IMMEDIATE``, so another process's writer makes them wait for the busy timeout instead of
failing with "database is locked"; readers never wait (WAL) and see one snapshot per :meth:`read`.
"""

from __future__ import annotations

import contextlib
import sqlite3
import threading
from collections.abc import Iterator
from pathlib import Path

from sqlite_utils import Database

from casl.core.errors import StorageError


def connect(
    path: Path, *, busy_timeout: float, synchronous: str, read_only: bool = False
) -> sqlite3.Connection:
    """A connection to ``path`` in autocommit mode (transactions are opened by hand), with the
    store's pragmas; ``busy_timeout`` in seconds; ``synchronous``: ``"FULL"`` or ``"NORMAL"``.
    ``read_only``: for a file on read-only media (or without write permission), opened
    ``immutable``: SQLite then neither writes nor needs the WAL's shared-memory file beside it
    (which it could not make there)."""
    try:
        if read_only:
            uri = f"{path.resolve().as_uri()}?mode=ro&immutable=1"
            conn = sqlite3.connect(uri, uri=True, isolation_level=None, check_same_thread=False)
            conn.execute("PRAGMA query_only=ON")
            conn.execute("PRAGMA foreign_keys=ON")
            return conn
        conn = sqlite3.connect(
            path, timeout=busy_timeout, isolation_level=None, check_same_thread=False
        )
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA foreign_keys=ON")
        conn.execute(f"PRAGMA synchronous={synchronous}")
        conn.execute(f"PRAGMA busy_timeout={int(busy_timeout * 1000)}")
    except sqlite3.Error as exc:
        raise StorageError(f"cannot open {str(path)!r}: {exc}") from exc
    return conn


class Connections:
    """The connections of every thread to one file (each thread opens its own on first use)."""

    def __init__(
        self, path: Path, *, busy_timeout: float, synchronous: str, read_only: bool = False
    ):
        self.path = path
        self.read_only = read_only
        self.busy_timeout = busy_timeout
        self.synchronous = synchronous
        self._local = threading.local()
        self._open: list[sqlite3.Connection] = []
        self._open_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._closed = False

    def db(self) -> Database:
        """This thread's connection."""
        db = getattr(self._local, "db", None)
        if db is not None:
            return db
        if self._closed:
            raise StorageError("the store is closed")
        conn = connect(
            self.path,
            busy_timeout=self.busy_timeout,
            synchronous=self.synchronous,
            read_only=self.read_only,
        )
        db = Database(conn)
        self._local.db = db
        self._local.depth = 0
        with self._open_lock:
            self._open.append(conn)
        return db

    @contextlib.contextmanager
    def write(self) -> Iterator[Database]:
        """One write transaction (nested calls become savepoints of the outer one)."""
        if self.read_only:
            raise StorageError(
                f"{str(self.path)!r} is opened read-only (read-only media or no write "
                "permission): nothing can be changed in it"
            )
        db = self.db()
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
                raise StorageError(
                    f"the database stayed busy for {self.busy_timeout:g} s "
                    f"(another program writing?): {exc}"
                ) from exc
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
    def read(self) -> Iterator[Database]:
        """One consistent snapshot for a multi-query read (inside a write: that transaction)."""
        db = self.db()
        if db.conn.in_transaction:
            yield db
            return
        db.conn.execute("BEGIN")
        try:
            yield db
        finally:
            if db.conn.in_transaction:
                db.conn.execute("COMMIT")

    def close(self) -> None:
        """Close every thread's connection; no new ones open afterwards."""
        self._closed = True
        with self._open_lock:
            for conn in self._open:
                with contextlib.suppress(sqlite3.Error):
                    conn.close()
            self._open.clear()
        self._local = threading.local()


def inserted_id(cursor: sqlite3.Cursor) -> int:
    """The row id an ``INSERT`` just made (sqlite3 types it optional; after an insert it is set)."""
    if cursor.lastrowid is None:
        raise RuntimeError("the INSERT made no row")
    return int(cursor.lastrowid)
