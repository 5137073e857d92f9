"""Fitted models as ``models`` rows: the whole ``casl.model/v2`` document in ``parameters``, the
fit's status, config, timings and metrics beside it, and the ids of the runs it was fitted to."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from sqlite_utils import Database

from casl.core.errors import InvalidConfig
from casl.core.margin_model import AnyModel, MarginModel, model_from_json_dict
from casl.core.model import SafetyModel
from casl.storage.checks import finite_or_none, int64, to_json
from casl.storage.records import StoredModel, model_from_row

if TYPE_CHECKING:
    from casl.learner import FitResult

COLUMNS = (
    "id, created, status, config, build_time, solve_time, n_samples, n_centers, metrics, run_ids, "
    "world"
)


def model_record(result: FitResult | AnyModel) -> tuple[AnyModel, dict[str, Any]]:
    """The model of a fit (or a bare model) and the ``status``, ``config``, ``build_time``,
    ``solve_time``, ``n_samples`` and ``metrics`` to store beside it."""
    from casl.learner import FitResult

    if isinstance(result, FitResult):
        return result.model, {
            "status": result.status,
            "config": result.config.model_dump(mode="json"),
            "build_time": result.build_time,
            "solve_time": result.solve_time,
            "n_samples": result.n_samples,
            "metrics": {
                "objective": result.objective,
                "n_constraints": result.n_constraints,
                **result.credit.summary(),
            },
        }
    if isinstance(result, SafetyModel | MarginModel):
        info = result.info.get("fit", {}) if isinstance(result.info.get("fit"), dict) else {}
        timings = info.get("timings", {}) if isinstance(info.get("timings"), dict) else {}
        return result, {
            "status": str(info.get("status", "unknown")),
            "config": info.get("config", {}),
            "build_time": finite_or_none(timings.get("build_s"), "build time"),
            "solve_time": finite_or_none(timings.get("solve_s"), "solve time"),
            "n_samples": info.get("samples") if isinstance(info.get("samples"), int) else None,
            "metrics": {},
        }
    raise InvalidConfig(
        "save_model takes a casl.FitResult, a casl.SafetyModel or a casl.MarginModel"
    )


def values(
    result: FitResult | AnyModel,
    run_ids: Sequence[int] | None,
    metrics: Mapping[str, Any] | None,
    world: str | None = None,
) -> list[Any]:
    """The ``models`` columns from ``status`` on, checked (``profile_id`` and ``created`` go
    first)."""
    model, row = model_record(result)
    row["metrics"] = {**row["metrics"], **dict(metrics or {})}
    ids = [int64(i, "run id") for i in (run_ids or ())]
    return [
        row["status"],
        to_json(row["config"], "config"),
        to_json(model.to_json_dict(), "model parameters"),
        row["build_time"],
        row["solve_time"],
        row["n_samples"],
        int(model.centers.shape[0]),
        to_json(row["metrics"], "metrics"),
        json.dumps(ids),
        world,
    ]


def insert(db: Database, profile_id: int, created: str, row: list[Any]) -> StoredModel:
    """Store one model row (:func:`values`) and return its record."""
    cursor = db.execute(
        "INSERT INTO models (profile_id, created, status, config, parameters, build_time, "
        "solve_time, n_samples, n_centers, metrics, run_ids, world) VALUES "
        "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [profile_id, created, *row],
    )
    rows = list(db.query(f"SELECT {COLUMNS} FROM models WHERE id = ?", [cursor.lastrowid]))
    return model_from_row(rows[0])


def listed(db: Database, profile_id: int) -> list[StoredModel]:
    """Every model of the profile, oldest first (without parameters)."""
    rows = db.query(f"SELECT {COLUMNS} FROM models WHERE profile_id = ? ORDER BY id", [profile_id])
    return [model_from_row(r) for r in rows]


def load(
    db: Database, profile_id: int, model_id: int | None = None, *, world: str | None = None
) -> AnyModel | None:
    """Model ``model_id`` of the profile (None: its latest, of ``world`` if given), or None if
    there is none."""
    if model_id is None and world is not None:
        sql, params = (
            "SELECT parameters FROM models WHERE profile_id = ? AND world = ? "
            "ORDER BY id DESC LIMIT 1",
            [profile_id, world],
        )
    elif model_id is None:
        sql, params = (
            "SELECT parameters FROM models WHERE profile_id = ? ORDER BY id DESC LIMIT 1",
            [profile_id],
        )
    else:
        sql, params = (
            "SELECT parameters FROM models WHERE id = ? AND profile_id = ?",
            [model_id, profile_id],
        )
    rows = list(db.query(sql, params))
    return model_from_json_dict(json.loads(rows[0]["parameters"])) if rows else None
