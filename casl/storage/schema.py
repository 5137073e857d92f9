"""The schema, applied with sqlite-utils ``Migrations`` (set ``casl``, recorded in
``_sqlite_migrations``) whenever a :class:`casl.storage.Store` opens a file. Tables and columns are
described in ``docs/storage.md``. Never edit a migration that has shipped: add ``m002_...``.
"""

from __future__ import annotations

from sqlite_utils import Database
from sqlite_utils.migrations import Migrations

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


@migrations()
def m002_model_world(db: Database) -> None:
    """Which world a model was fitted in (NULL: every world's runs, or unknown), so that "the
    latest model" of a profile that drives several worlds can be asked per world."""
    db.execute("ALTER TABLE models ADD COLUMN world TEXT")
    db.execute("CREATE INDEX models_profile_world ON models(profile_id, world, id)")


@migrations()
def m003_history_of_deletions(db: Database) -> None:
    """The ranking history also records a deleted run (kind ``deleted``): a rating or a place in
    the order can vanish with it, and the history should say why. SQLite cannot change a CHECK
    constraint, so the table is rebuilt with the same rows."""
    for sql in (
        """CREATE TABLE ranking_history_new (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            profile_id INTEGER NOT NULL REFERENCES profiles(id) ON DELETE CASCADE,
            created TEXT NOT NULL,
            kind TEXT NOT NULL CHECK (kind IN ('order', 'ratings', 'cleared', 'deleted')),
            entries TEXT NOT NULL,
            comfortable_from INTEGER)""",
        "INSERT INTO ranking_history_new SELECT id, profile_id, created, kind, entries, "
        "comfortable_from FROM ranking_history",
        "DROP TABLE ranking_history",
        "ALTER TABLE ranking_history_new RENAME TO ranking_history",
        "CREATE INDEX ranking_history_profile ON ranking_history(profile_id, id)",
    ):
        db.execute(sql)


# The app's run time limit when m004 shipped (app.tabstate.RUN_TIME_LIMIT) [s]. A migration never
# changes: a later limit needs a migration of its own.
M004_TIME_LIMIT_S = 180.0


@migrations()
def m004_timed_out_runs(db: Database) -> None:
    """A run that ended by the time limit has its own outcome, ``timeout``: it reached neither the
    goal nor an obstacle, so it is no success (it enters the fit only once rated, as a stopped run
    does) and no failure. The app has stored such runs as ``timeout``, which the fit used to take
    for successes; a run that lasted the app's whole limit but says ``stopped`` or nothing gets
    it too. Recognised by its duration, ``(n_samples - 1) dt`` at the limit (to half a step); a
    run with a label of its own (an imported one) or a failure keeps what it has."""
    db.execute(
        "UPDATE demonstrations SET outcome = 'timeout' "
        "WHERE failed = 0 AND label IS NULL AND (outcome IS NULL OR outcome = 'stopped') "
        "AND (n_samples - 1) * dt >= ? - dt / 2",
        [M004_TIME_LIMIT_S],
    )
