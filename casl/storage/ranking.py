"""The user's ranking of a profile's successful runs: its checks, its columns, its history.

The ranking in force is the ``rank`` (kind ``order``) or ``rating`` (kind ``ratings``) column of the
runs plus ``profiles.ranking_kind`` and ``profiles.comfortable_from``; every change also adds a
``ranking_history`` row. How the ranking becomes labels: :mod:`casl.storage.labels`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlite_utils import Database

from casl.errors import InvalidConfig, RunNotFound
from casl.storage.checks import int64
from casl.storage.records import Ranking, RankingChange


def order_groups(
    order: Sequence[int | Sequence[int]], comfortable_from: int | None
) -> tuple[list[list[Any]], int | None]:
    """The groups of ``order`` (a lone id is a group of one) and the checked threshold."""
    if isinstance(order, str | bytes) or not isinstance(order, Sequence):
        raise InvalidConfig("order must be a list of run ids or of groups of run ids")
    groups = [[g] if isinstance(g, int | np.integer) else list(g) for g in order]
    if any(not g for g in groups):
        raise InvalidConfig("a ranking group is empty")
    if comfortable_from is not None:
        comfortable_from = int64(comfortable_from, "comfortable_from")
        if not 0 <= comfortable_from <= len(groups):
            raise InvalidConfig(
                f"comfortable_from must lie in 0..{len(groups)}, got {comfortable_from}"
            )
    return groups, comfortable_from


def rating_values(ratings: Mapping[int, int], comfortable_from: int) -> tuple[dict[int, int], int]:
    """``{run id: rating}`` and the threshold, checked."""
    if not isinstance(ratings, Mapping):
        raise InvalidConfig("ratings must map run ids to integer ratings")
    threshold = int64(comfortable_from, "comfortable_from")
    return {int64(k, "run id"): int64(v, "rating") for k, v in ratings.items()}, threshold


def rankable(db: Database, profile_id: int, profile_name: str, ids: Sequence[object]) -> list[int]:
    """``ids`` as run ids of successful runs of the profile, each once."""
    runs = {
        r["id"]: r["failed"]
        for r in db.query(
            "SELECT id, failed FROM demonstrations WHERE profile_id = ?", [profile_id]
        )
    }
    out = []
    for run_id in ids:
        rid = int64(run_id, "run id")
        if rid not in runs:
            raise RunNotFound(f"profile {profile_name!r} has no run {rid}")
        if runs[rid]:
            raise InvalidConfig(f"run {rid} failed: only successful runs are ranked")
        out.append(rid)
    if len(set(out)) != len(out):
        raise InvalidConfig("a run appears twice in the ranking")
    return out


def replace(
    db: Database,
    profile_id: int,
    created: str,
    kind: str,
    entries: Any,
    comfortable_from: int | None,
    column: str | None = None,
    values: Sequence[tuple[int, int]] = (),
) -> None:
    """Clear every run's rank and rating, set ``column`` (``rank`` or ``rating``) from
    ``(value, run id)`` pairs, and record the change (``kind`` ``cleared``: no ranking)."""
    db.execute(
        "UPDATE demonstrations SET rank = NULL, rating = NULL WHERE profile_id = ?", [profile_id]
    )
    if column is not None:
        db.conn.executemany(
            f"UPDATE demonstrations SET {column} = ? WHERE id = ? AND profile_id = ?",
            [(v, rid, profile_id) for v, rid in values],
        )
    db.execute(
        "UPDATE profiles SET ranking_kind = ?, comfortable_from = ? WHERE id = ?",
        [None if kind == "cleared" else kind, comfortable_from, profile_id],
    )
    db.execute(
        "INSERT INTO ranking_history (profile_id, created, kind, entries, comfortable_from) "
        "VALUES (?, ?, ?, ?, ?)",
        [profile_id, created, kind, json.dumps(entries), comfortable_from],
    )


def read(db: Database, profile_id: int, profile: Mapping[str, Any]) -> Ranking:
    """The ranking in force (``profile``: the profile's row)."""
    kind = profile["ranking_kind"]
    if kind is None:
        return Ranking(None, (), None, {})
    column = "rank" if kind == "order" else "rating"
    rows = list(
        db.query(
            f"SELECT id, {column} AS v FROM demonstrations WHERE profile_id = ? "
            f"AND {column} IS NOT NULL AND failed = 0 ORDER BY {column}, id",
            [profile_id],
        )
    )
    levels = sorted({r["v"] for r in rows})
    order = tuple(tuple(r["id"] for r in rows if r["v"] == level) for level in levels)
    threshold = profile["comfortable_from"]
    if kind == "order":  # a deleted run may have emptied a group: count the groups left before it
        split = None if threshold is None else sum(1 for level in levels if level < threshold)
        return Ranking("order", order, split, {})
    return Ranking("ratings", order, threshold, {r["id"]: r["v"] for r in rows})


def history(db: Database, profile_id: int) -> list[RankingChange]:
    """Every change of the profile's ranking, oldest first."""
    rows = db.query("SELECT * FROM ranking_history WHERE profile_id = ? ORDER BY id", [profile_id])
    return [
        RankingChange(
            r["id"], r["created"], r["kind"], json.loads(r["entries"]), r["comfortable_from"]
        )
        for r in rows
    ]
