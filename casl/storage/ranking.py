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

from casl.core.errors import InvalidConfig, RunNotFound
from casl.data.rewards import RATINGS, TOO_CLOSE_BELOW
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
            f"SELECT id, {column} AS v, rank FROM demonstrations WHERE profile_id = ? "
            f"AND {column} IS NOT NULL AND failed = 0 ORDER BY {column}, rank, id",
            [profile_id],
        )
    )
    threshold = profile["comfortable_from"]
    if kind == "order":  # a deleted run may have emptied a group: count the groups left before it
        levels = sorted({r["v"] for r in rows})
        order = tuple(tuple(r["id"] for r in rows if r["v"] == level) for level in levels)
        split = None if threshold is None else sum(1 for level in levels if level < threshold)
        return Ranking("order", order, split, {})
    # ratings: a group per rating, split by the answers to "which felt safer?" (the rank column)
    keys = sorted({(r["v"], r["rank"] is not None, r["rank"] or 0) for r in rows})
    order = tuple(
        tuple(r["id"] for r in rows if (r["v"], r["rank"] is not None, r["rank"] or 0) == key)
        for key in keys
    )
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


# ---- rating one run the way the app does ---------------------------------------------------


def shown_ratings(ranking: Ranking) -> tuple[dict[int, int], int]:
    """The ratings of ``ranking`` as the app shows them, and the lowest rating not too close
    (1: nothing is too close; :data:`casl.data.rewards.TOO_CLOSE_BELOW` until the person picks one).
    An order (set by a script) has its groups spread over 1..5."""
    if ranking.kind == "ratings":
        return dict(ranking.ratings), int(ranking.comfortable_from or TOO_CLOSE_BELOW)
    if ranking.kind == "order":
        n = len(ranking.order)
        levels = [1 + round(4 * index / (n - 1)) if n > 1 else 5 for index in range(n)]
        ratings = {rid: level for level, g in zip(levels, ranking.order, strict=True) for rid in g}
        split = ranking.comfortable_from or 0  # the first comfortable group's level
        return ratings, (levels[split] if 0 < split < n else 1)
    return {}, TOO_CLOSE_BELOW


def fine_order(ranking: Ranking) -> list[list[int]] | None:
    """The order of a ratings ranking if answers split some rating into several groups, else
    None (the ratings say it all)."""
    if ranking.kind != "ratings":
        return None
    levels = [ranking.ratings[g[0]] for g in ranking.order if g]
    return [list(g) for g in ranking.order] if len(levels) != len(set(levels)) else None


def order_of(ranking: Ranking) -> tuple[list[list[int]], set[int]]:
    """An order ranking as groups, least safe first, and the runs too close."""
    groups = [list(g) for g in ranking.order]
    return groups, {r for g in groups[: ranking.comfortable_from or 0] for r in g}


def first_comfortable(groups: list[list[int]], close: set[int]) -> int:
    """The index of the first group not entirely too close (groups below it are semisafe)."""
    return next((i for i, g in enumerate(groups) if not set(g) <= close), len(groups))


def rated_in_order(
    groups: list[list[int]], shown: dict[int, int], run_id: int, rating: int
) -> list[list[int]]:
    """``groups`` (least safe first) with ``run_id`` moved to where ``rating`` is shown: into the
    first group shown at that rating, else into a group of its own after those shown below it.
    ``shown``: each ranked run's rating as the app shows it. Every other run keeps its place; a
    rating the run already shows changes nothing."""
    if shown.get(run_id) == rating:
        return groups
    level = {i: shown[g[0]] for i, g in enumerate(groups) if g}
    rest = [[r for r in g if r != run_id] for g in groups]
    same = [i for i, v in level.items() if v == rating]
    if same:
        rest[same[0]].append(run_id)
    else:
        below = [i for i, v in level.items() if v < rating]
        rest.insert(max(below) + 1 if below else 0, [run_id])
    return [g for g in rest if g]


def rated(ranking: Ranking, run_id: int, rating: int) -> Ranking:
    """The ranking after the person rates ``run_id`` ``rating`` (what to store): ratings (or none)
    gain or change one rating, keeping the threshold and the answers' order (the run goes in the
    middle of its new rating's runs, at that rating's own reward: nothing said it is more or less
    safe than them); an order moves the run to where ``rating`` is shown."""
    if rating not in RATINGS:
        raise InvalidConfig(f"a rating is one of {RATINGS}, got {rating!r}")
    ratings, comfortable = shown_ratings(ranking)
    if ranking.kind == "order":
        groups, close = order_of(ranking)
        groups = rated_in_order(groups, ratings, run_id, rating)
        close = (close - {run_id}) | ({run_id} if rating < comfortable else set())
        return Ranking("order", tuple(map(tuple, groups)), first_comfortable(groups, close), {})
    order = fine_order(ranking)
    if order is not None and ratings.get(run_id) != rating:
        order = [kept for g in order if (kept := [r for r in g if r != run_id])]
        same = [i for i, g in enumerate(order) if ratings[g[0]] == rating]
        if len(same) % 2:  # tie it with the middle group: its rating's own reward
            order[same[len(same) // 2]].append(run_id)
        else:  # a group of its own between the two middle ones (or after all)
            order.insert(same[len(same) // 2] if same else len(order), [run_id])
    ratings[run_id] = rating
    return Ranking("ratings", tuple(map(tuple, order or ())), comfortable, ratings)
