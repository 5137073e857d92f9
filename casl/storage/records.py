"""What the store hands back: small frozen records, and how they are read from rows."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from casl.data.demonstrations import Label

RUN_COLUMNS = (
    "id, name, session_id, import_id, world, dynamics, dynamics_params, outcome, failed, "
    "label, reward, rank, rating, clearance, assist, dt, n_samples, state_dim, "
    "control_dim, metadata, extra, created"
)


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
    kind: Literal["order", "ratings", "cleared", "deleted"]
    entries: Any  # list of id groups, {"id": rating}, or for "deleted" the run that went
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
    world: str | None = None


def run_from_row(row: Mapping[str, Any]) -> StoredRun:
    return StoredRun(
        id=row["id"],
        name=row["name"],
        session_id=row["session_id"],
        import_id=row["import_id"],
        world=row["world"],
        dynamics=row["dynamics"],
        outcome=row["outcome"],
        failed=bool(row["failed"]),
        label=row["label"],
        reward=row["reward"],
        rank=row["rank"],
        rating=row["rating"],
        clearance=row["clearance"],
        assist=None if row["assist"] is None else bool(row["assist"]),
        dt=row["dt"],
        n_samples=row["n_samples"],
        created=row["created"],
        metadata=json.loads(row["metadata"]),
    )


def model_from_row(row: Mapping[str, Any]) -> StoredModel:
    return StoredModel(
        id=row["id"],
        created=row["created"],
        status=row["status"],
        config=json.loads(row["config"]),
        build_time=row["build_time"],
        solve_time=row["solve_time"],
        n_samples=row["n_samples"],
        n_centers=row["n_centers"],
        metrics=json.loads(row["metrics"]),
        run_ids=tuple(json.loads(row["run_ids"])),
        world=row["world"],
    )
