"""The :class:`ProfileStore`: every read and write of one profile's sessions, runs, ranking and
models. Each query is filtered by the profile's id; ids of another profile are "not found"."""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike
from sqlite_utils import Database

from casl.core.errors import (
    InvalidConfig,
    InvalidDemonstration,
    ProfileNotFound,
    RunNotFound,
    SessionNotFound,
    StorageError,
)
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset, Demonstration
from casl.data.rewards import RewardConfig
from casl.storage import labels, pins
from casl.storage import models as stored_models
from casl.storage import ranking as rankings
from casl.storage.checks import int64, token, write_atomically
from casl.storage.connection import inserted_id
from casl.storage.records import (
    RUN_COLUMNS,
    Ranking,
    RankingChange,
    StoredModel,
    StoredRun,
    run_from_row,
)
from casl.storage.runs import decode_run, dynamics_clash, dynamics_difference, run_record

if TYPE_CHECKING:
    from casl.learner import FitResult
    from casl.storage.store import Store

opened = object()  # only Store.open_profile makes ProfileStore handles
_RUN_COLUMNS_D = ", ".join("d." + c.strip() for c in RUN_COLUMNS.split(","))
_MODEL_COLUMNS = (
    "id, created, status, config, build_time, solve_time, n_samples, n_centers, metrics, run_ids"
)


class ProfileStore:
    """Every read and write of one profile (made by :meth:`Store.open_profile`; thread-safe)."""

    def __init__(self, store: Store, profile_id: int, name: str, *, _opened: object = None):
        if _opened is not opened:
            raise TypeError("a ProfileStore comes from Store.open_profile(name, pin)")
        # What a profile needs of its store, through the store's public surface only: the
        # connections (one per thread; writes take turns) and its clock.
        self._connections = store.connections
        self._now = store.now
        self.id = profile_id
        self.name = name

    def __repr__(self) -> str:
        return f"ProfileStore(name={self.name!r})"

    def _alive(self, db: Database) -> dict[str, Any]:
        rows = list(db.query("SELECT * FROM profiles WHERE id = ?", [self.id]))
        if not rows:
            raise ProfileNotFound(f"profile {self.name!r} has been deleted", name=self.name)
        return rows[0]

    def _no_run(self, run_id: int) -> RunNotFound:
        return RunNotFound(f"profile {self.name!r} has no run {run_id}")

    def _name_taken(self, db: Database, name: str) -> bool:
        return bool(
            list(
                db.query(
                    "SELECT 1 FROM demonstrations WHERE profile_id = ? AND name = ?",
                    [self.id, name],
                )
            )
        )

    # sessions
    def start_session(self, world: str) -> int:
        """A new driving session in ``world``; returns its id."""
        world = token(world, "world")
        with self._connections.write() as db:
            self._alive(db)
            cursor = db.execute(
                "INSERT INTO sessions (profile_id, world, started) VALUES (?, ?, ?)",
                [self.id, world, self._now()],
            )
            return inserted_id(cursor)

    def end_session(self, session_id: int) -> None:
        """Mark a session ended (again: no change)."""
        with self._connections.write() as db:
            self._session(db, session_id)
            db.execute(
                "UPDATE sessions SET ended = coalesce(ended, ?) WHERE id = ? AND profile_id = ?",
                [self._now(), session_id, self.id],
            )

    def sessions(self) -> list[dict[str, Any]]:
        """``{"id", "world", "started", "ended", "n_runs"}`` of every session, oldest first."""
        return list(
            self._connections.db().query(
                "SELECT s.id, s.world, s.started, s.ended, (SELECT count(*) FROM demonstrations d "
                "WHERE d.session_id = s.id AND d.profile_id = s.profile_id) AS n_runs "
                "FROM sessions s WHERE s.profile_id = ? ORDER BY s.id",
                [self.id],
            )
        )

    def _session(self, db: Database, session_id: object) -> dict[str, Any]:
        sid = int64(session_id, "session_id")
        rows = list(
            db.query("SELECT * FROM sessions WHERE id = ? AND profile_id = ?", [sid, self.id])
        )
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

        ``run`` is a :class:`casl.Demonstration` (its id, label, reward, dt, outcome and metadata
        are kept) or ``(states (k, n), controls (k, m))``, which needs ``outcome`` and ``dt`` [s].
        ``world`` defaults to the session's; ``clearance`` is the run's minimum distance to the
        obstacles [m]; ``dynamics`` defaults to the one model whose dimensions match.
        """
        with self._connections.write() as db:
            record = self._prepare(
                db,
                run,
                outcome=outcome,
                session_id=session_id,
                world=world,
                assist=assist,
                dt=dt,
                clearance=clearance,
                dynamics=dynamics,
                dynamics_params=dynamics_params,
                metadata=metadata,
            )
            return self._insert(db, record)

    def _prepare(
        self,
        db: Database,
        run: Demonstration | tuple[ArrayLike, ArrayLike],
        *,
        session_id: int | None,
        import_id: int | None = None,
        keep_rank: bool = True,
        **fields: Any,
    ) -> dict[str, Any]:
        """The row of one run (:func:`casl.storage.runs.run_record`), in its session's world."""
        record = {
            "profile_id": self.id,
            "session_id": session_id,
            "import_id": import_id,
            **run_record(run, **fields),
        }
        if not keep_rank:
            record["rank"] = None
        if session_id is not None:
            session = self._session(db, session_id)
            if record["world"] is not None and record["world"] != session["world"]:
                raise InvalidDemonstration(
                    f"{record['world']!r} differs from session {session_id}'s {session['world']!r}",
                    demonstration=record["name"],
                    field="world",
                )
            record["world"] = session["world"]
        record["created"] = self._now()
        return record

    def _insert(self, db: Database, record: dict[str, Any]) -> StoredRun:
        self._alive(db)
        self._check_dynamics(db, record)
        states, controls = record.pop("_states"), record.pop("_controls")
        given = record["name"]
        if given is not None and self._name_taken(db, given):
            raise InvalidDemonstration(
                f"profile {self.name!r} already holds a run with this id; "
                "delete it or rename the run",
                demonstration=given,
                field="id",
            )
        record["name"] = given if given is not None else f"new-{secrets.token_hex(8)}"
        columns = ", ".join(record)
        marks = ", ".join("?" for _ in record)
        cursor = db.execute(
            f"INSERT INTO demonstrations ({columns}) VALUES ({marks})", list(record.values())
        )
        run_id = inserted_id(cursor)
        if given is None:
            name, n = f"run-{run_id}", 1
            while self._name_taken(db, name):
                name, n = f"run-{run_id}.{n}", n + 1
            db.execute("UPDATE demonstrations SET name = ? WHERE id = ?", [name, run_id])
        db.execute(
            "INSERT INTO samples (demonstration_id, states, controls) VALUES (?, ?, ?)",
            [run_id, states, controls],
        )
        return self._run(db, run_id)

    def _check_dynamics(self, db: Database, record: Mapping[str, Any]) -> None:
        """Refuse a run driven with another model (or parameters) than the runs already in its
        world: such a world could no longer be loaded, fitted or exported. Runs without a world
        are fitted and exported only with all of the profile's runs (no ``--world`` picks them),
        so they must share the model of every run, and every run theirs: else the profile could
        no longer be fitted or exported as a whole."""
        world = record["world"]
        where_sql = "" if world is None else " AND (world = ? OR world IS NULL)"
        rows = list(  # one row per world and model: the runs of one are alike
            db.query(
                "SELECT min(name) AS name, world, dynamics, dynamics_params FROM demonstrations "
                f"WHERE profile_id = ?{where_sql} GROUP BY world, dynamics, dynamics_params "
                "ORDER BY world IS NOT ?, min(id)",
                [self.id, *([] if world is None else [world]), world],
            )
        )
        clash = dynamics_clash(rows, record["dynamics"], record["dynamics_params"])
        if clash is None:
            return
        where = f"world {world!r}" if world is not None else "the runs without a world"
        differ = dynamics_difference(
            (record["dynamics"], record["dynamics_params"]),
            (clash["dynamics"], clash["dynamics_params"]),
        )
        if clash["world"] != world:
            raise InvalidDemonstration(
                f"was driven with {differ} as run {clash['name']!r} of profile {self.name!r}; "
                "runs without a world are fitted and exported only with all of a profile's runs, "
                "so they must share one model with every run: nothing was stored (give the "
                "dataset a `world`, or use another profile)",
                demonstration=record["name"],
                field="dynamics_params",
            )
        raise InvalidDemonstration(
            f"was driven with {differ} as the runs in {where} of profile {self.name!r} were (e.g. "
            f"{clash['name']!r}); the runs of one world share one model, so nothing was stored "
            "(use another profile or world)",
            demonstration=record["name"],
            field="dynamics_params",
        )

    def _run(self, db: Database, run_id: object) -> StoredRun:
        rid = int64(run_id, "run id")
        rows = list(
            db.query(
                f"SELECT {RUN_COLUMNS} FROM demonstrations WHERE id = ? AND profile_id = ?",
                [rid, self.id],
            )
        )
        if not rows:
            raise self._no_run(rid)
        return run_from_row(rows[0])

    def run(self, run_id: int) -> StoredRun:
        return self._run(self._connections.db(), run_id)

    def runs(self, world: str | None = None) -> list[StoredRun]:
        """This profile's runs (optionally of one world), oldest first, without samples."""
        sql = f"SELECT {RUN_COLUMNS} FROM demonstrations WHERE profile_id = ?"
        params: list[Any] = [self.id]
        if world is not None:
            sql += " AND world = ?"
            params.append(token(world, "world"))
        return [run_from_row(r) for r in self._connections.db().query(sql + " ORDER BY id", params)]

    def samples(self, run_id: int) -> tuple[np.ndarray, np.ndarray]:
        """``(states (k, n), controls (k, m))`` of one run, read-only float64 arrays."""
        rid = int64(run_id, "run id")
        rows = list(
            self._connections.db().query(
                "SELECT d.name, d.n_samples, d.state_dim, d.control_dim, s.states, s.controls "
                "FROM demonstrations d JOIN samples s ON s.demonstration_id = d.id "
                "WHERE d.id = ? AND d.profile_id = ?",
                [rid, self.id],
            )
        )
        if not rows:
            raise self._no_run(rid)
        return decode_run(rows[0])

    def delete_run(self, run_id: int) -> StoredRun:
        """Delete one run and its samples; returns what it was. The ranking keeps the other runs'
        order, and the ranking history records the deletion (kind ``deleted``, entries
        ``{"run", "name", "world", "outcome", "rating", "rank"}``)."""
        rid = int64(run_id, "run id")
        with self._connections.write() as db:
            profile = self._alive(db)
            run = self._run(db, rid)
            db.execute("DELETE FROM demonstrations WHERE id = ? AND profile_id = ?", [rid, self.id])
            db.execute(
                "INSERT INTO ranking_history (profile_id, created, kind, entries, comfortable_from) "
                "VALUES (?, ?, 'deleted', ?, ?)",
                [
                    self.id,
                    self._now(),
                    json.dumps(
                        {
                            "run": rid,
                            "name": run.name,
                            "world": run.world,
                            "outcome": run.outcome,
                            "rating": run.rating,
                            "rank": run.rank,
                        }
                    ),
                    profile["comfortable_from"],
                ],
            )
            return run

    # rankings (casl.storage.ranking)
    def set_ranking(
        self, order: Sequence[int | Sequence[int]], comfortable_from: int | None = None
    ) -> None:
        """The user's order of successful runs, least safe first; an entry may be a group of run ids
        felt equal. Groups before index ``comfortable_from`` are semisafe (None or 0: all safe).
        Runs left out are placed by clearance (:mod:`casl.storage.labels`). Replaces ratings."""
        groups, comfortable_from = rankings.order_groups(order, comfortable_from)
        with self._connections.write() as db:
            self._alive(db)
            it = iter(rankings.rankable(db, self.id, self.name, [i for g in groups for i in g]))
            groups = [[next(it) for _ in g] for g in groups]
            pairs = [(index, rid) for index, g in enumerate(groups) for rid in g]
            rankings.replace(
                db, self.id, self._now(), "order", groups, comfortable_from, "rank", pairs
            )

    def set_ratings(
        self,
        ratings: Mapping[int, int],
        comfortable_from: int,
        *,
        order: Sequence[Sequence[int]] | None = None,
    ) -> None:
        """Ratings of successful runs (1..5 in the app: higher = felt safer, each a fixed reward,
        :func:`casl.rating_rewards`); runs rated below ``comfortable_from`` are semisafe. ``order``
        (groups of rated run ids, least safe first: the answers to "which felt safer?") orders the
        runs that share a rating. Replaces the order; the history keeps ``{id: rating}``, or with
        an ``order`` ``{"ratings": {id: rating}, "order": groups}``."""
        values, threshold = rankings.rating_values(ratings, comfortable_from)
        groups = [] if order is None else rankings.order_groups(order, None)[0]
        with self._connections.write() as db:
            self._alive(db)
            rankings.rankable(db, self.id, self.name, list(values))
            entries: dict[str, Any] = {str(k): v for k, v in values.items()}
            if order is not None:
                groups = [[int(i) for i in g if int(i) in values] for g in groups]
                groups = [g for g in groups if g]
                entries = {"ratings": entries, "order": groups}
            rankings.replace(
                db,
                self.id,
                self._now(),
                "ratings",
                entries,
                threshold,
                "rating",
                [(v, k) for k, v in values.items()],
            )
            db.conn.executemany(
                "UPDATE demonstrations SET rank = ? WHERE id = ? AND profile_id = ?",
                [(index, rid, self.id) for index, g in enumerate(groups) for rid in g],
            )

    def rate(self, run_id: int, rating: int) -> None:
        """Rate one successful run 1..5 the way the app does (:func:`casl.storage.ranking.rated`):
        with ratings in force (or none) the rating joins them, keeping the threshold (default
        :data:`casl.data.rewards.TOO_CLOSE_BELOW`) and the order of the answers to "which felt
        safer?"; while an order set by :meth:`set_ranking` is in force the run moves within it."""
        with self._connections.read() as db:
            profile = self._alive(db)
            rankings.rankable(db, self.id, self.name, [run_id])
            in_force = rankings.read(db, self.id, profile)
        change = rankings.rated(in_force, int(run_id), rating)
        if change.kind == "order":
            self.set_ranking(change.order, change.comfortable_from)
        else:
            self.set_ratings(
                change.ratings, int(change.comfortable_from or 1), order=change.order or None
            )

    def clear_ranking(self) -> None:
        """Forget the ranking (kept in the history); runs fall back to the default order."""
        with self._connections.write() as db:
            self._alive(db)
            rankings.replace(db, self.id, self._now(), "cleared", [], None)

    def ranking(self) -> Ranking:
        with self._connections.read() as db:
            return rankings.read(db, self.id, self._alive(db))

    def ranking_history(self) -> list[RankingChange]:
        return rankings.history(self._connections.db(), self.id)

    # datasets
    def dataset(self, world: str | None = None, *, rewards: RewardConfig | None = None) -> Dataset:
        """The runs as a :class:`casl.Dataset`, labelled by the rule of
        :mod:`casl.storage.labels`."""
        return self.dataset_with_run_ids(world, rewards=rewards)[0]

    def dataset_with_run_ids(
        self, world: str | None = None, *, rewards: RewardConfig | None = None
    ) -> tuple[Dataset, tuple[int, ...]]:
        """:meth:`dataset` and the ids of its runs, in its order, read in one snapshot (for
        ``save_model(..., run_ids=...)`` after a fit elsewhere). Stopped runs nobody ranked are
        left out (:func:`casl.storage.labels.in_fit`)."""
        cfg = rewards or RewardConfig()
        sql = (
            f"SELECT {_RUN_COLUMNS_D}, s.states, s.controls FROM demonstrations d "
            "JOIN samples s ON s.demonstration_id = d.id WHERE d.profile_id = ?"
        )
        params: list[Any] = [self.id]
        if world is not None:
            sql += " AND d.world = ?"
            params.append(token(world, "world"))
        with self._connections.read() as db:
            profile = self._alive(db)
            rows = list(db.query(sql + " ORDER BY d.id", params))
            in_force = rankings.read(db, self.id, profile)
        labels.number(rows)
        fitted = labels.in_fit(rows, in_force)
        return labels.dataset(fitted, in_force, cfg), tuple(r["id"] for r in fitted)

    def import_dataset(self, dataset: Dataset, *, source: str | None = None) -> list[StoredRun]:
        """Store every run of ``dataset`` in one transaction, or none of them: a run whose id this
        profile already holds, whose fields do not fit, or whose dynamics differ from the runs
        already in its world rejects the whole import, and the database is as it was. Extra fields
        ``world``, ``clearance`` and ``assist`` fill those columns (a run without ``world`` takes
        the dataset's own top-level ``world``, if it names one); ranks are kept unless the profile
        has a ranking of its own."""
        if not isinstance(dataset, Dataset):
            raise InvalidConfig("import_dataset takes a casl.Dataset (see casl.load_dataset)")
        if source is not None and (not isinstance(source, str) or len(source) > 1000):
            raise InvalidConfig("source must be text of at most 1000 characters")
        names = [d.id for d in dataset.demonstrations]
        default_world = (dataset.model_extra or {}).get("world")
        with self._connections.write() as db:
            profile = self._alive(db)
            keep_rank = profile["ranking_kind"] is None
            clash = [n for n in names if self._name_taken(db, n)]
            if clash:
                raise InvalidDemonstration(
                    f"profile {self.name!r} already holds a run with this id "
                    "(imported before?); nothing was imported",
                    demonstration=clash[0],
                    field="id",
                )
            import_id = inserted_id(
                db.execute(
                    "INSERT INTO imports (profile_id, created, source, n_runs) VALUES (?, ?, ?, ?)",
                    [self.id, self._now(), source, len(names)],
                )
            )
            return [
                self._insert(
                    db,
                    self._prepare(
                        db,
                        demo,
                        outcome=None,
                        session_id=None,
                        world=None if (demo.model_extra or {}).get("world") else default_world,
                        assist=None,
                        dt=dataset.dt_of(demo),
                        clearance=None,
                        dynamics=dataset.dynamics,
                        dynamics_params=dataset.dynamics_params,
                        metadata=None,
                        import_id=import_id,
                        keep_rank=keep_rank,
                    ),
                )
                for demo in dataset.demonstrations
            ]

    def export_dataset(
        self,
        path: str | os.PathLike[str] | None = None,
        *,
        world: str | None = None,
        rewards: RewardConfig | None = None,
    ) -> Dataset:
        """:meth:`dataset`, written as ``casl.dataset/v1`` to ``path`` if given (atomically)."""
        dataset = self.dataset(world, rewards=rewards)
        if path is not None:
            write_atomically(Path(path), json.dumps(dataset.to_json_dict()))
        return dataset

    # models (casl.storage.models)
    def save_model(
        self,
        result: FitResult | SafetyModel,
        *,
        run_ids: Sequence[int] | None = None,
        metrics: Mapping[str, Any] | None = None,
        world: str | None = None,
    ) -> StoredModel:
        """Store a fitted model (a :class:`casl.FitResult` or a bare :class:`casl.SafetyModel`),
        with the world whose runs it was fitted to (None: all of them, or unknown)."""
        row = stored_models.values(
            result, run_ids, metrics, None if world is None else token(world, "world")
        )
        created = self._now()
        with self._connections.write() as db:
            self._alive(db)
            return stored_models.insert(db, self.id, created, row)

    def models(self) -> list[StoredModel]:
        """Every stored model of this profile, oldest first (without parameters)."""
        return stored_models.listed(self._connections.db(), self.id)

    def model(self, model_id: int) -> SafetyModel:
        mid = int64(model_id, "model id")
        model = stored_models.load(self._connections.db(), self.id, mid)
        if model is None:
            raise StorageError(f"profile {self.name!r} has no model {mid}")
        return model

    def export_model(
        self, path: str | os.PathLike[str], *, world: str | None = None
    ) -> SafetyModel:
        """Write the latest model (of ``world``, if given) as ``casl.model/v2`` to ``path``
        (atomically); StorageError if there is none."""
        model = self.latest_model(world)
        if model is None:
            where = f" for world {world!r}" if world is not None else ""
            raise StorageError(
                f"profile {self.name!r} has no model{where} yet; run `casl fit --profile "
                f"{self.name}{'' if world is None else ' --world ' + world}`"
            )
        write_atomically(Path(path), json.dumps(model.to_json_dict(), indent=1))
        return model

    def latest_model(self, world: str | None = None) -> SafetyModel | None:
        """The newest stored model, or the newest fitted to ``world``'s runs; None if none."""
        return stored_models.load(
            self._connections.db(), self.id, world=None if world is None else token(world, "world")
        )

    # PIN
    def set_pin(self, pin: str | None) -> None:
        """Set, change (or with None remove) this profile's PIN; resets the lockout counters."""
        pin_hash = pins.new_pin_hash(pin)
        with self._connections.write() as db:
            self._alive(db)
            pins.set_pin_hash(db, self.id, pin_hash)
