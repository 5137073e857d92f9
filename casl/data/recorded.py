"""Flat per-sample arrays split into runs, as keyword arguments of :class:`casl.Dataset`: the
rules of :mod:`casl.data.importers` (which reads CSV files), here apart so that
:meth:`casl.Dataset.from_arrays` needs no import of the importers (one-way imports)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casl.core.dynamics import make_dynamics
from casl.core.errors import InvalidDemonstration, InvalidFile
from casl.core.kernel import Array

LABEL_ALIASES: dict[str, str] = {"unsafe": "failure", "daring": "semisafe"}
DEFAULT_REWARDS = {"safe": 1.0, "semisafe": 0.5, "failure": -0.5}
GAP = 3.0  # a step this many times the median one starts a new run


def runs_from_arrays(
    states: ArrayLike,
    labels: Sequence[str] | str,
    *,
    run: Sequence[Any] | None = None,
    t: ArrayLike | None = None,
    rewards: ArrayLike | None = None,
    controls: ArrayLike | None = None,
    dt: float | None = None,
    dynamics: str = "single_integrator",
    dynamics_params: dict[str, Any] | None = None,
    gap: float = GAP,
    source: str = "arrays",
) -> dict[str, Any]:
    """The keyword arguments of :class:`casl.Dataset` for runs from flat per-sample arrays
    (:mod:`casl.data.importers`' rules): ``states (k, n)``, ``labels`` one per sample (or one for
    all), ``run``/``t``/``rewards`` ``(k,)``, ``controls (k, m)``; the notes in ``imported``."""
    x = _matrix(states, "states")
    k = len(x)
    if k < 2:
        raise InvalidFile(f"{source}: needs at least 2 samples, got {k}")
    label_list = [labels] * k if isinstance(labels, str) else [str(v) for v in labels]
    _same_length(label_list, k, "labels", source)
    notes: list[str] = []
    aliased = sorted({v for v in label_list if v in LABEL_ALIASES})
    for alias in aliased:
        notes.append(f"label {alias!r} read as {LABEL_ALIASES[alias]!r}")
    label_list = [LABEL_ALIASES.get(v, v) for v in label_list]
    times = None if t is None else _vector(t, "t", k, source)
    reward = None if rewards is None else _vector(rewards, "reward", k, source)
    u = None if controls is None else _matrix(controls, "controls")
    if u is not None:
        _same_length(u, k, "controls", source)
    if run is not None:
        _same_length(run, k, "run", source)
        starts, rule = _runs_by_column(list(run), source), "a new run at each new 'run' value"
    else:
        starts, rule = _runs_by_gaps(x, label_list, times, gap)
    notes.append(f"runs: {rule} ({len(starts) - 1} runs)")
    if times is None and dt is None:
        raise InvalidFile(f"{source}: give dt (the sample period [s]) or a 't' column")
    if reward is None:
        notes.append("no rewards: safe 1.0, semisafe 0.5, failure -0.5 (r_f < 0 <= r_b < r_s)")
    if u is None:
        notes.append("no controls: taken from finite differences of the states")
    demos, dts = [], []
    names = _run_names(run, starts)
    for i, (a, b) in enumerate(itertools.pairwise(starts)):
        name = names[i]
        run_labels = set(label_list[a:b])
        if len(run_labels) != 1:
            raise InvalidDemonstration(
                f"has labels {sorted(run_labels)}: a run has one label", demonstration=name
            )
        label = run_labels.pop()
        demo: dict[str, Any] = {"id": name, "label": label, "states": x[a:b]}
        if label in DEFAULT_REWARDS:
            demo["reward"] = DEFAULT_REWARDS[label]
        if reward is not None:
            values = np.unique(reward[a:b])
            if len(values) != 1:
                raise InvalidDemonstration(
                    f"has {len(values)} rewards: a run has one", demonstration=name, field="reward"
                )
            demo["reward"] = float(values[0])
        if u is not None:
            demo["controls"] = u[a:b]
        if times is not None:
            steps = np.diff(times[a:b])
            if len(steps) and not np.all(steps > 0):
                raise InvalidDemonstration(
                    "its times do not increase", demonstration=name, field="t"
                )
            dts.append(float(np.median(steps)) if len(steps) else np.nan)
        demos.append(demo)
    base_dt = dt if dt is not None else float(np.nanmedian(dts))
    for demo, own in zip(demos, dts, strict=False):
        if np.isfinite(own) and abs(own - base_dt) > 0.01 * base_dt:
            demo["dt"] = own
    params = dict(dynamics_params or {})
    make_dynamics(dynamics, state_dim=x.shape[1], **params)  # a bad name or bound: refused here
    return {
        "dynamics": dynamics,
        "dynamics_params": params,
        "dt": base_dt,
        "demonstrations": demos,
        "imported": {"from": source, "notes": notes},
    }


def _matrix(values: ArrayLike, name: str) -> Array:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidFile(f"{name} must be numbers: {exc}") from None
    if arr.ndim != 2:
        raise InvalidFile(f"{name} must be a 2-D array (samples x coordinates), got {arr.ndim}-D")
    if not np.all(np.isfinite(arr)):
        row = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidFile(f"{name}: sample {row} is NaN or infinite")
    return arr


def _vector(values: ArrayLike, name: str, k: int, source: str) -> Array:
    arr = np.asarray(values, dtype=float).reshape(-1)
    _same_length(arr, k, name, source)
    if not np.all(np.isfinite(arr)):
        raise InvalidFile(
            f"{source}: {name} of sample {int(np.argmax(~np.isfinite(arr)))} is not finite"
        )
    return arr


def _same_length(values: Sequence[Any] | Array, k: int, name: str, source: str) -> None:
    if len(values) != k:
        raise InvalidFile(f"{source}: {len(values)} {name} for {k} samples")


def _runs_by_column(run: list[Any], source: str) -> list[int]:
    """Row indices where each run starts, and the end: ``[0, ..., k]``."""
    starts = [0] + [i for i in range(1, len(run)) if run[i] != run[i - 1]] + [len(run)]
    seen: set[Any] = set()
    for a in starts[:-1]:
        if run[a] in seen:
            raise InvalidFile(
                f"{source}: run {run[a]!r} comes back after another run's rows; give each "
                "run's rows together"
            )
        seen.add(run[a])
    return starts


def _runs_by_gaps(
    x: Array, labels: list[str], t: Array | None, gap: float
) -> tuple[list[int], str]:
    """Run starts without a run column (module docstring), and the rule said in words."""
    k = len(x)
    cut = np.zeros(k - 1, dtype=bool)
    cut |= np.array([labels[i + 1] != labels[i] for i in range(k - 1)])
    if t is not None:
        step = np.diff(t)
        forward = step[step > 0]
        typical = float(np.median(forward)) if len(forward) else 0.0
        cut |= (step <= 0) | (step > gap * typical)
        rule = f"no 'run' column: a new run where the label changes or t steps back or by more than {gap:g} x its median step"
    else:
        dist = np.linalg.norm(np.diff(x, axis=0), axis=1)
        moving = dist[dist > 0]  # a robot at rest for a while must not make every step a gap
        typical = float(np.median(moving)) if len(moving) else 0.0
        cut |= (dist > gap * typical) if typical > 0 else np.zeros_like(cut)
        rule = f"no 'run' or 't' column: a new run where the label changes or the state jumps more than {gap:g} x the median step ({typical:.3g})"
    return [0, *(np.flatnonzero(cut) + 1).tolist(), k], rule


def _run_names(run: Sequence[Any] | None, starts: list[int]) -> list[str]:
    if run is not None:
        return [str(run[a]) for a in starts[:-1]]
    return [f"run-{i:03d}" for i in range(len(starts) - 1)]


__all__ = ["DEFAULT_REWARDS", "GAP", "LABEL_ALIASES", "runs_from_arrays"]
