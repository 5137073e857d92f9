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
  ``daring`` (semisafe) (:data:`casl.data.recorded.LABEL_ALIASES`); a run has one label.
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
:class:`casl.core.errors.InvalidFile` (the file) or :class:`casl.core.errors.InvalidDemonstration`
(a run), both :class:`casl.CaslError`.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casl.core.dynamics import dynamics_class
from casl.core.errors import InvalidFile
from casl.core.kernel import Array
from casl.data.demonstrations import Dataset
from casl.data.recorded import DEFAULT_REWARDS, GAP, runs_from_arrays

RESERVED = ("run", "t", "label", "reward")


@dataclass(frozen=True)
class Imported:
    """What an import made: the dataset and what it decided on the way (to say to the user)."""

    dataset: Dataset
    notes: list[str] = field(default_factory=list)


def from_arrays(states: ArrayLike, labels: Sequence[str] | str, **options: Any) -> Imported:
    """Runs from flat per-sample arrays (module docstring; the options of
    :func:`casl.data.recorded.runs_from_arrays`): the dataset and its notes."""
    dataset = Dataset(**runs_from_arrays(states, labels, **options))
    return Imported(dataset, list((dataset.model_extra or {})["imported"]["notes"]))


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


__all__ = ["DEFAULT_REWARDS", "GAP", "Imported", "from_arrays", "from_csv"]
