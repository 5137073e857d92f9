"""A run as the ``demonstrations`` and ``samples`` rows it is stored as.

Samples are float64 little-endian bytes, row-major, ``(n_samples, state_dim)`` and
``(n_samples, control_dim)``; they round-trip bit for bit.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casl.core.dynamics import DYNAMICS, make_dynamics
from casl.core.errors import InvalidConfig, InvalidDemonstration, StorageError
from casl.data.demonstrations import Demonstration
from casl.storage.checks import finite_or_none, int64, printable, short, to_json, token

FAILURE_OUTCOMES = frozenset({"collision", "failure"})
# Runs that reached neither the goal nor an obstacle: stopped by the driver, or ended by the
# simulator's time limit (``casl.Simulator``'s ``timeout``). No success, no failure: they enter
# the fit only once rated (:func:`casl.storage.labels.in_fit`).
FIT_ONCE_RATED = frozenset({"stopped", "timeout"})
_F8 = np.dtype("<f8")


def as_samples(value: ArrayLike, what: str) -> np.ndarray:
    """``value`` as a finite ``(k >= 2, d >= 1)`` float64 array, else
    :class:`InvalidDemonstration`."""
    try:
        arr = np.asarray(value, dtype=_F8)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidDemonstration("must be a 2-D array of numbers", field=what) from exc
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 1:
        raise InvalidDemonstration(f"must be (k >= 2, d >= 1), got shape {arr.shape}", field=what)
    if not np.all(np.isfinite(arr)):
        raise InvalidDemonstration("holds NaN or infinite values", field=what)
    return arr


def encode(samples: np.ndarray) -> bytes:
    return np.ascontiguousarray(samples, dtype=_F8).tobytes()


def decode(blob: bytes, k: int, d: int, run: str) -> np.ndarray:
    """The read-only ``(k, d)`` array of a stored blob; :class:`StorageError` if its size is off."""
    if len(blob) != k * d * _F8.itemsize:
        raise StorageError(
            f"run {run!r}: stored samples have {len(blob)} bytes, expected {k * d * 8}"
        )
    return np.frombuffer(blob, dtype=_F8).reshape(k, d)


def decode_run(row: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(states, controls)`` of a row holding ``name, n_samples, state_dim, control_dim, states,
    controls``."""
    return (
        decode(row["states"], row["n_samples"], row["state_dim"], row["name"]),
        decode(row["controls"], row["n_samples"], row["control_dim"], row["name"]),
    )


def dynamics_of(dynamics: str | None, n: int, m: int) -> str:
    """``dynamics`` checked against ``n`` states and ``m`` controls; for None the one model that
    has those dimensions."""
    if dynamics is None:
        fits = [
            name for name, cls in DYNAMICS.items() if (cls.state_dim, cls.control_dim) == (n, m)
        ]
        if len(fits) != 1:
            raise InvalidDemonstration(
                f"no single dynamics model has {n} states and {m} controls; "
                f"pass dynamics= one of {sorted(DYNAMICS)}",
                field="dynamics",
            )
        return fits[0]
    if dynamics not in DYNAMICS:
        raise InvalidDemonstration(
            f"unknown dynamics {short(dynamics)}; expected one of {sorted(DYNAMICS)}",
            field="dynamics",
        )
    cls = DYNAMICS[dynamics]
    if (cls.state_dim, cls.control_dim) != (n, m):
        raise InvalidDemonstration(
            f"a profile holds planar runs: {dynamics} here needs {cls.state_dim} states and "
            f"{cls.control_dim} controls, got {n} and {m} (fit other robots' runs from a dataset "
            "file: casl fit)",
            field="states",
        )
    return dynamics


def canonical_dynamics(dynamics: str, params_json: str) -> tuple[str, str]:
    """``(dynamics, params)`` with every parameter spelled out (defaults filled in), so that two
    runs driven with the same model compare equal whichever parameters their files named."""
    try:
        params = make_dynamics(dynamics, **json.loads(params_json)).params()
    except (TypeError, ValueError, KeyError, json.JSONDecodeError):
        return dynamics, params_json
    return dynamics, json.dumps(params, sort_keys=True)


def dynamics_clash(
    rows: Sequence[Mapping[str, Any]], dynamics: str, params_json: str
) -> Mapping[str, Any] | None:
    """The first of ``rows`` (``name, dynamics, dynamics_params``) driven with another model than
    ``dynamics`` with ``params_json``, or None. Runs of one world of one profile share one model:
    a fit and a filter assume one set of dynamics."""
    mine = canonical_dynamics(dynamics, params_json)
    return next(
        (r for r in rows if canonical_dynamics(r["dynamics"], r["dynamics_params"]) != mine), None
    )


def dynamics_difference(mine: tuple[str, str], theirs: tuple[str, str]) -> str:
    """How two ``(dynamics, params JSON)`` differ, in words: ``"lookahead 0.5, not 0.3"``."""
    (a, a_params), (b, b_params) = canonical_dynamics(*mine), canonical_dynamics(*theirs)
    if a != b:
        return f"{a} dynamics, not {b}"
    pa, pb = json.loads(a_params), json.loads(b_params)
    keys = sorted(k for k in {*pa, *pb} if pa.get(k) != pb.get(k))
    return ", ".join(f"{k} {pa.get(k, 'unset')}, not {pb.get(k, 'unset')}" for k in keys)


def run_record(
    run: Demonstration | tuple[ArrayLike, ArrayLike],
    *,
    outcome: str | None,
    world: str | None,
    assist: bool | None,
    dt: float | None,
    clearance: float | None,
    dynamics: str | None,
    dynamics_params: Mapping[str, Any] | None,
    metadata: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """The ``demonstrations`` columns of one run, every field checked (errors name the run and the
    field), plus its encoded samples under ``_states`` and ``_controls``. ``profile_id``,
    ``session_id``, ``import_id`` and ``created`` are the caller's to add."""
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
        states, controls = as_samples(run[0], "states"), as_samples(run[1], "controls")
        if states.shape[0] != controls.shape[0]:
            raise InvalidDemonstration(
                f"{controls.shape[0]} controls for {states.shape[0]} states", field="controls"
            )
        if outcome is None:
            raise InvalidDemonstration(
                "a run given as arrays needs its outcome (e.g. 'success')", field="outcome"
            )
    else:
        raise InvalidConfig("run must be a casl.Demonstration or a (states, controls) pair")

    def check(field: str, fn: Callable[..., Any], *args: Any) -> Any:
        try:
            return fn(*args)
        except InvalidConfig as exc:
            raise InvalidDemonstration(str(exc), demonstration=name, field=field) from None

    if outcome is not None:
        outcome = check("outcome", printable, outcome, "outcome")
    if dt is None:
        raise InvalidDemonstration(
            "the sample period [s] is required", demonstration=name, field="dt"
        )
    dt = check("dt", finite_or_none, dt, "dt")
    if dt <= 0:
        raise InvalidDemonstration(f"must be positive, got {dt}", demonstration=name, field="dt")
    clearance = check("clearance", finite_or_none, clearance, "clearance")
    if assist is not None and not isinstance(assist, bool | np.bool_):
        raise InvalidDemonstration(
            f"must be true or false, got {short(assist)}", demonstration=name, field="assist"
        )
    if rank is not None:
        rank = check("rank", int64, rank, "rank")
    meta_json = check("metadata", to_json, dict(metadata or {}), "metadata")
    extra_json = check("extra", to_json, extra, "extra fields")
    params = dict(dynamics_params or {})
    params_json = check("dynamics_params", to_json, params, "dynamics_params")
    try:
        dyn = dynamics_of(dynamics, states.shape[1], controls.shape[1])
        make_dynamics(dyn, **params)
    except InvalidDemonstration as exc:
        raise InvalidDemonstration(
            str(exc).split(": ", 1)[-1], demonstration=name, field=exc.field
        ) from None
    except (TypeError, ValueError) as exc:
        raise InvalidDemonstration(str(exc), demonstration=name, field="dynamics_params") from None
    if world is not None:
        world = check("world", token, world, "world")
    failed = label == "failure" if label is not None else outcome in FAILURE_OUTCOMES
    return {
        "name": name,
        "world": world,
        "dynamics": dyn,
        "dynamics_params": params_json,
        "outcome": outcome,
        "failed": int(failed),
        "label": label,
        "reward": reward,
        "rank": rank,
        "clearance": clearance,
        "assist": None if assist is None else int(bool(assist)),
        "dt": dt,
        "n_samples": states.shape[0],
        "state_dim": states.shape[1],
        "control_dim": controls.shape[1],
        "metadata": meta_json,
        "extra": extra_json,
        "_states": encode(states),
        "_controls": encode(controls),
    }
