"""Recorded runs in: flat arrays or a CSV file, one row per sample, to a :class:`casl.Dataset`.

A row is one sample: its state, its run's ``label``, optionally its ``run``, time ``t``, the
run's ``reward`` and the controls. The rules, in this order:

* **Runs.** Rows with the same ``run`` value are one run, in the order the rows come (a run
  value that comes back after another run's rows is refused: the file is not one run per
  block). Without a ``run`` column, a new run starts where the label changes, where ``t`` does
  not increase or jumps by more than ``gap`` (3) times the median time step, and, without
  ``t``, where the state jumps by more than ``gap`` times the median distance between
  consecutive samples (a run starts where the last one did not end). Which rule applied is said
  in :attr:`Imported.notes`.
* **Time.** ``dt`` is the median time step of the runs (a run whose own median step differs by
  more than 1 % keeps its own ``dt``); without ``t``, ``dt`` must be given.
* **Labels.** ``safe``, ``semisafe``, ``failure``, and the aliases ``unsafe`` (failure) and
  ``daring`` (semisafe) (:data:`casl.demonstrations.LABEL_ALIASES`); a run has one label.
* **Rewards.** A run has one reward; without them, ``safe`` 1.0, ``semisafe`` 0.5 and
  ``failure`` -0.5 (the contract ``r_f < 0 <= r_b < r_s``).
* **Columns** (CSV): ``run``, ``t``, ``label``, ``reward`` by name; controls are the columns
  named ``u_*``, ``u`` + a state column's name (``ux`` beside ``x``) or the dynamics' control
  names (``v``, ``omega``), unless named; every other column is a state coordinate, in order.
* **Controls.** Without them, finite differences of the states
  (:meth:`casl.ControlAffine.controls_from_states`).
* **Contacts.** A failed run's contact is its last sample (:mod:`casl.learner.rows`).

Every note (aliases read, rewards or controls filled in, how runs were split) is kept in the
dataset's ``imported`` field and said by ``casl dataset from-csv``. Errors are
:class:`casl.errors.InvalidFile` (the file) or :class:`casl.errors.InvalidDemonstration` (a run),
both :class:`casl.CaslError`.
"""

from __future__ import annotations

import csv
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casl.demonstrations import LABEL_ALIASES, Dataset
from casl.dynamics import dynamics_class, make_dynamics
from casl.errors import InvalidDemonstration, InvalidFile
from casl.kernel import Array

DEFAULT_REWARDS = {"safe": 1.0, "semisafe": 0.5, "failure": -0.5}
GAP = 3.0  # a step this many times the median one starts a new run
RESERVED = ("run", "t", "label", "reward")


@dataclass(frozen=True)
class Imported:
    """What an import made: the dataset and what it decided on the way (to say to the user)."""

    dataset: Dataset
    notes: list[str] = field(default_factory=list)


def from_arrays(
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
) -> Imported:
    """Runs from flat per-sample arrays (module docstring): ``states (k, n)``, ``labels`` one per
    sample (or one for all), ``run``/``t``/``rewards`` ``(k,)``, ``controls (k, m)``."""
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
    dataset = Dataset(
        dynamics=dynamics,
        dynamics_params=params,
        dt=base_dt,
        demonstrations=demos,
        imported={"from": source, "notes": notes},  # type: ignore[call-arg]
    )
    return Imported(dataset, notes)


def from_csv(
    path: str | Path,
    *,
    dt: float | None = None,
    dynamics: str = "single_integrator",
    dynamics_params: dict[str, Any] | None = None,
    states: Sequence[str] | None = None,
    controls: Sequence[str] | None = None,
    gap: float = GAP,
) -> Imported:
    """Runs from a CSV file with a header row (module docstring). Columns ``run``, ``t``,
    ``label``, ``reward`` by name; ``controls`` named, or those called ``u_*`` or the dynamics'
    control names (``ux``, ``uy``, ...); the states named, or every other column in order."""
    source = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except UnicodeDecodeError as exc:
        raise InvalidFile(f"{source}: not a text CSV file ({exc.reason})") from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if len(rows) < 3:
        raise InvalidFile(f"{source}: needs a header row and at least 2 samples")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    for number, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise InvalidFile(
                f"{source}, line {number}: {len(row)} values for {len(header)} columns"
            )
    column = {name: i for i, name in enumerate(header)}
    if len(column) != len(header):
        raise InvalidFile(f"{source}: a column name is used twice")
    if "label" not in column:
        raise InvalidFile(f"{source}: no 'label' column (safe, semisafe, failure, unsafe, daring)")
    control_cols = _control_columns(header, controls, dynamics, source)
    state_cols = (
        list(states)
        if states
        else [h for h in header if h not in RESERVED and h not in control_cols]
    )
    for name in [*state_cols, *control_cols]:
        if name not in column:
            raise InvalidFile(f"{source}: no column {name!r}; the columns are {', '.join(header)}")
    if not state_cols:
        raise InvalidFile(f"{source}: no state columns besides {', '.join(RESERVED)}")

    def numbers(names: Sequence[str]) -> Array:
        out = np.empty((len(body), len(names)))
        for j, name in enumerate(names):
            for i, row in enumerate(body):
                try:
                    out[i, j] = float(row[column[name]])
                except ValueError:
                    raise InvalidFile(
                        f"{source}, line {i + 2}, column {name!r}: not a number: "
                        f"{row[column[name]]!r}"
                    ) from None
        return out

    result = from_arrays(
        numbers(state_cols),
        [row[column["label"]].strip() for row in body],
        run=[row[column["run"]].strip() for row in body] if "run" in column else None,
        t=numbers(["t"])[:, 0] if "t" in column else None,
        rewards=numbers(["reward"])[:, 0] if "reward" in column else None,
        controls=numbers(control_cols) if control_cols else None,
        dt=dt,
        dynamics=dynamics,
        dynamics_params=dynamics_params,
        gap=gap,
        source=source,
    )
    result.notes.insert(0, f"states: columns {', '.join(state_cols)}")
    return result


def _control_columns(
    header: list[str], given: Sequence[str] | None, dynamics: str, source: str
) -> list[str]:
    """The control columns: those given, else ``u_*``, ``u`` + a state column's name (``ux``
    beside ``x``) and the dynamics' own control names (``v``, ``omega``)."""
    if given:
        return list(given)
    named = getattr(dynamics_class(dynamics), "control_names", ())
    fixed = set(named) if isinstance(named, tuple) else set()
    return [
        h
        for h in header
        if h.startswith("u_") or h in fixed or (h.startswith("u") and h[1:] in header)
    ]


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
        typical = float(np.median(dist))
        cut |= dist > gap * typical
        rule = f"no 'run' or 't' column: a new run where the label changes or the state jumps more than {gap:g} x the median step ({typical:.3g})"
    return [0, *(np.flatnonzero(cut) + 1).tolist(), k], rule


def _run_names(run: Sequence[Any] | None, starts: list[int]) -> list[str]:
    if run is not None:
        return [str(run[a]) for a in starts[:-1]]
    return [f"run-{i:03d}" for i in range(len(starts) - 1)]


__all__ = ["DEFAULT_REWARDS", "GAP", "Imported", "from_arrays", "from_csv"]
