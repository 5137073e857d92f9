"""Demonstrations (runs) and datasets, and the ``casl.dataset/v1`` file format.

A demonstration is one run: ``states: (k, n)`` and ``controls: (k, m)`` sampled every ``dt``
seconds, one ``label`` (``safe``, ``semisafe`` or ``failure``) and one safety ``reward`` for every
sample of it. The data contract of the paper: ``r_f < 0`` for failures, ``0 <= r_b < r_s`` for
semisafe and safe runs. Validation rejects anything else with a message naming the demonstration
and the field, so a bad run never reaches the learner: always a :class:`casl.CaslError`
(:class:`~casl.core.errors.InvalidDemonstration`, :class:`~casl.core.errors.InvalidFile`), whether
the dataset is built in memory, read from a file or imported (:mod:`casl.data.importers`).

Research data names labels differently: ``unsafe`` is read as ``failure`` and ``daring`` as
``semisafe`` (:data:`casl.data.recorded.LABEL_ALIASES`; the importers say so). Controls may be left
out: the dataset then takes them from finite differences of the states (:meth:`casl.ControlAffine.
controls_from_states`) and marks the run's ``metadata["controls"]`` so. The default fit reads
controls only on semisafe runs (their barrier condition) and to tell the leading points of a
wheelchair's failed run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from casl.core.dynamics import DYNAMICS, ControlAffine, make_dynamics
from casl.core.errors import CaslError, InvalidDemonstration, InvalidFile, first_error
from casl.core.files import read_json, write_json
from casl.data.recorded import LABEL_ALIASES, runs_from_arrays

DATASET_FORMAT: Literal["casl.dataset/v1"] = "casl.dataset/v1"
Label = Literal["safe", "semisafe", "failure"]
SUCCESS_LABELS: tuple[Label, ...] = ("safe", "semisafe")
FINITE_DIFFERENCES = "finite differences of the states"  # metadata["controls"] of such a run

Samples = Annotated[
    np.ndarray,
    PlainSerializer(lambda a: np.asarray(a).tolist(), return_type=list),
]


def _as_samples(value: Any, info: ValidationInfo) -> np.ndarray | None:
    demo = info.data.get("id")
    if value is None and info.field_name == "controls":
        return None
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InvalidDemonstration(
            "must be a list of equal-length lists of numbers",
            demonstration=demo,
            field=info.field_name,
        ) from exc
    if arr.ndim != 2:
        raise InvalidDemonstration(
            f"must be a 2-D list (samples x dimensions), got {arr.ndim}-D",
            demonstration=demo,
            field=info.field_name,
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise InvalidDemonstration(
            f"sample {bad} is NaN or infinite", demonstration=demo, field=info.field_name
        )
    arr.setflags(write=False)
    return arr


class Demonstration(BaseModel):
    """One run: samples, its label and its one reward (see the module docstring)."""

    model_config = ConfigDict(arbitrary_types_allowed=True, extra="allow", frozen=True)

    id: str = Field(min_length=1, max_length=200)
    label: Label
    reward: float
    states: Samples
    controls: Samples = None  # type: ignore[assignment]  # None: the dataset fills them in
    dt: float | None = Field(default=None, description="sample period [s]; the dataset's if None")
    rank: int | None = Field(default=None, description="the user's rank among successful runs")
    outcome: str | None = None
    metadata: dict[str, Any] = Field(default_factory=dict)

    _check_states = field_validator("states", "controls", mode="before")(_as_samples)

    def __init__(self, **data: Any):
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise _as_casl_error(exc, {"demonstrations": [data]}, prefix=()) from None

    @model_validator(mode="before")
    @classmethod
    def _keep_given_label(cls, data: Any) -> Any:
        """An aliased label is kept as given in ``metadata["label"]``, so what was read as what
        can be said (:meth:`Dataset.notes`)."""
        if isinstance(data, dict) and data.get("label") in LABEL_ALIASES:
            metadata = data.get("metadata")
            metadata = dict(metadata) if isinstance(metadata, dict) else {}
            metadata.setdefault("label", data["label"])
            data = {**data, "metadata": metadata}
        return data

    @field_validator("label", mode="before")
    @classmethod
    def _alias(cls, value: Any) -> Any:
        """``unsafe`` -> ``failure``, ``daring`` -> ``semisafe`` (:data:`LABEL_ALIASES`)."""
        if isinstance(value, str) and value not in (*SUCCESS_LABELS, "failure", *LABEL_ALIASES):
            raise ValueError(
                f"must be 'safe', 'semisafe' or 'failure' (or 'unsafe', 'daring', read as "
                f"failure and semisafe), got {value!r}"
            )
        return LABEL_ALIASES.get(value, value) if isinstance(value, str) else value

    @field_validator("reward", "dt")
    @classmethod
    def _finite(cls, value: float | None, info: ValidationInfo) -> float | None:
        if value is not None and not math.isfinite(value):
            raise InvalidDemonstration(
                "must be a finite number", demonstration=info.data.get("id"), field=info.field_name
            )
        return value

    @model_validator(mode="after")
    def _check_contract(self) -> Demonstration:
        def bad(message: str, field: str) -> InvalidDemonstration:
            return InvalidDemonstration(message, demonstration=self.id, field=field)

        k = self.states.shape[0]
        if k < 2:
            raise bad(f"needs at least 2 samples, got {k}", "states")
        if self.controls is not None and self.controls.shape[0] != k:
            raise bad(f"has {self.controls.shape[0]} controls for {k} states", "controls")
        if self.dt is not None and self.dt <= 0:
            raise bad(f"must be positive, got {self.dt}", "dt")
        if self.label == "failure" and self.reward >= 0:
            raise bad(f"a failure needs a negative reward (r_f < 0), got {self.reward}", "reward")
        if self.label != "failure" and self.reward < 0:
            raise bad(
                f"a {self.label} run needs a reward >= 0 (0 <= r_b < r_s), got {self.reward}",
                "reward",
            )
        return self

    @property
    def is_failure(self) -> bool:
        return self.label == "failure"

    def __len__(self) -> int:
        return int(self.states.shape[0])


class Dataset(BaseModel):
    """A set of runs of one dynamics model; the in-memory form of ``casl.dataset/v1``."""

    model_config = ConfigDict(extra="allow", frozen=True)

    format: Literal["casl.dataset/v1"] = DATASET_FORMAT
    dynamics: str = "single_integrator"
    dynamics_params: dict[str, Any] = Field(default_factory=dict)
    dt: float = Field(gt=0, allow_inf_nan=False, description="default sample period [s]")
    demonstrations: list[Demonstration] = Field(default_factory=list)

    def __init__(self, **data: Any):
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise _as_casl_error(exc, data) from None

    @field_validator("dynamics")
    @classmethod
    def _known_dynamics(cls, value: str) -> str:
        if value not in DYNAMICS:
            raise ValueError(f"unknown dynamics {value!r}; expected one of {sorted(DYNAMICS)}")
        return value

    @model_validator(mode="after")
    def _check_dataset(self) -> Dataset:
        try:
            model = self.dynamics_model()
        except ValueError as exc:  # bad dynamics_params: InvalidConfig
            raise InvalidDemonstration(str(exc), field="dynamics_params") from None
        seen: set[str] = set()
        for demo in self.demonstrations:
            if demo.id in seen:
                raise InvalidDemonstration("id is used twice", demonstration=demo.id, field="id")
            seen.add(demo.id)
            if demo.states.shape[1] != model.state_dim:
                raise InvalidDemonstration(
                    f"states have {demo.states.shape[1]} columns; {self.dynamics} needs "
                    f"{model.state_dim}",
                    demonstration=demo.id,
                    field="states",
                )
            if demo.controls is None:
                continue
            if demo.controls.shape[1] != model.control_dim:
                raise InvalidDemonstration(
                    f"controls have {demo.controls.shape[1]} columns; {self.dynamics} needs "
                    f"{model.control_dim}",
                    demonstration=demo.id,
                    field="controls",
                )
        safe = [d.reward for d in self.demonstrations if d.label == "safe"]
        semisafe = [d for d in self.demonstrations if d.label == "semisafe"]
        if safe:
            for demo in semisafe:
                if demo.reward >= min(safe):
                    raise InvalidDemonstration(
                        f"a semisafe reward must be below every safe reward (r_b < r_s); "
                        f"{demo.reward} >= {min(safe)}",
                        demonstration=demo.id,
                        field="reward",
                    )
        if any(d.controls is None for d in self.demonstrations):
            filled = [self._with_controls(d, model) for d in self.demonstrations]
            object.__setattr__(self, "demonstrations", filled)  # frozen: set once, here
        return self

    def _with_controls(self, demo: Demonstration, model: ControlAffine) -> Demonstration:
        """``demo``, its controls from finite differences of its states if it has none."""
        if demo.controls is not None:
            return demo
        controls = model.controls_from_states(demo.states, self.dt_of(demo))
        controls.setflags(write=False)
        metadata = {**demo.metadata, "controls": FINITE_DIFFERENCES}
        return demo.model_copy(update={"controls": controls, "metadata": metadata})

    def notes(self) -> list[str]:
        """What validation read for the user (to say, as ``casl fit`` does): label aliases and
        controls taken from finite differences, with how many runs each."""
        out = []
        given = [d.metadata.get("label") for d in self.demonstrations]
        for alias, label in LABEL_ALIASES.items():
            n = given.count(alias)
            if n:
                out.append(f"{n} run(s) labelled {alias!r} read as {label!r}")
        n = sum(d.metadata.get("controls") == FINITE_DIFFERENCES for d in self.demonstrations)
        if n:
            out.append(f"{n} run(s) without controls: taken from {FINITE_DIFFERENCES}")
        return out

    def dynamics_model(self) -> ControlAffine:
        """The dynamics object the runs were recorded with (a model of any dimension, the
        single integrator's, takes it from the runs' state columns)."""
        cols = self.demonstrations[0].states.shape[1] if self.demonstrations else None
        return make_dynamics(self.dynamics, state_dim=cols, **self.dynamics_params)

    def dt_of(self, demo: Demonstration) -> float:
        """The sample period of ``demo`` [s]."""
        return demo.dt if demo.dt is not None else self.dt

    @property
    def failures(self) -> list[Demonstration]:
        return [d for d in self.demonstrations if d.is_failure]

    @property
    def successes(self) -> list[Demonstration]:
        return [d for d in self.demonstrations if not d.is_failure]

    @classmethod
    def from_arrays(cls, states: Any, labels: Any, **options: Any) -> Dataset:
        """Runs from flat per-sample arrays, ``states (k, n)`` and ``labels`` (one per sample),
        with optional ``run``, ``t``, ``rewards``, ``controls``, ``dt``, ``dynamics``: the
        rules of :mod:`casl.data.importers` (:func:`casl.data.recorded.runs_from_arrays`), whose
        notes (aliases read, rewards or controls filled in, how runs were split) the dataset keeps
        in its ``imported`` field."""
        return cls(**runs_from_arrays(states, labels, **options))

    def with_demonstrations(self, demonstrations: list[Demonstration]) -> Dataset:
        """A copy holding ``demonstrations`` instead (validated again)."""
        data = self.model_dump(exclude={"demonstrations"})
        return Dataset(**data, demonstrations=demonstrations)

    def to_json_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json", exclude_none=True)

    def save(self, path: str | Path) -> None:
        """Write ``casl.dataset/v1`` JSON to ``path`` (atomically: see :mod:`casl.core.files`)."""
        write_json(path, self.to_json_dict())

    @classmethod
    def from_json_dict(cls, data: Any) -> Dataset:
        """Validate a parsed ``casl.dataset/v1`` document; raises :class:`InvalidDemonstration`
        or :class:`InvalidFile` naming the demonstration and field at fault."""
        if not isinstance(data, dict):
            raise InvalidFile("a casl dataset must be a JSON object")
        if data.get("format") != DATASET_FORMAT:
            raise InvalidFile(
                f"field 'format' must be {DATASET_FORMAT!r}, got {data.get('format')!r}"
            )
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise _as_casl_error(exc, data) from None


def _as_casl_error(
    exc: ValidationError, data: dict[str, Any], prefix: tuple[str | int, ...] | None = None
) -> Exception:
    """The first pydantic error, said in casl's words (demonstration id and field); ``prefix``
    ``()`` for a lone demonstration's errors (read as the first of ``data``'s)."""
    err = first_error(exc)
    loc, message = err.loc, err.message
    if prefix is not None:
        loc = ("demonstrations", 0, *loc)
    if isinstance(err.cause, CaslError):  # said in casl's words already (a nested __init__)
        return err.cause
    if len(loc) >= 2 and loc[0] == "demonstrations" and isinstance(loc[1], int):
        demos = data.get("demonstrations") or []
        demo = demos[loc[1]] if loc[1] < len(demos) else None
        demo_id = demo.get("id") if isinstance(demo, dict) else None
        field = ".".join(str(p) for p in loc[2:]) or None
        return InvalidDemonstration(
            message,
            demonstration=str(demo_id) if demo_id is not None else f"#{loc[1]}",
            field=field,
        )
    field = ".".join(str(p) for p in loc) or "document"
    return InvalidFile(f"field {field!r}: {message}")


def load_dataset(path: str | Path) -> Dataset:
    """Read and validate a ``casl.dataset/v1`` JSON file."""
    return Dataset.from_json_dict(read_json(path, kind="dataset"))
