"""The learned safety value function and its ``casl.model/v2`` file (``v1`` files still load).

``h(p) = sum_i theta_i exp(-|p - c_i|^2 / (2 sigma_i^2)) + bias`` is a function on the floor, with
``h >= 0`` the safe set. The assist keeps it above its level at the robot's *barrier points*
(:class:`casl.core.barrier.BarrierPoints`, ``barrier`` in the file): for a fit of the wheelchair,
the rim of its round footprint and the same rim carried to the look-ahead point and halfway to it,
so the whole chair stays in the learned safe set whatever its heading; for a ``casl.model/v1`` file,
the one look-ahead point (unicycle) or the position (single integrator). The safety of a state is
the least ``h`` over its learned barrier points (:meth:`SafetyModel.h_states`).

Everything needed to evaluate ``h`` is in the file; the fit's configuration, status, timings and
its evidence (where failed runs started and touched something) ride along.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from casl.core.barrier import BarrierKind, BarrierPoints
from casl.core.dynamics import DYNAMICS, HEADING_CONVENTION, ControlAffine, make_dynamics
from casl.core.errors import InvalidModel, first_error
from casl.core.files import read_json, write_json
from casl.core.kernel import Array, rbf_features, row_blocks

MODEL_FORMAT = "casl.model/v2"
MODEL_FORMAT_V1 = "casl.model/v1"
FORMULA = "h(p) = sum_i theta_i exp(-|p - c_i|^2 / (2 sigma_i^2)) + bias"
# Kernel entries (points x centres) evaluated at once by h and grad: a dense (k, c) matrix of all
# the training samples' footprint points was 27 M entries on cluttered (over 200 MB for each of
# its temporaries), and in blocks of this size the same sum takes about half the time.
BLOCK_ENTRIES = 1 << 18


@dataclass(frozen=True, eq=False)
class SafetyModel:
    """An RBF safety value function ``h`` read at barrier points (see the module docstring).

    ``sigma`` is the main width; ``widths`` gives one per centre (default: ``sigma`` for all).
    ``barrier``: where ``h`` is read (default: the dynamics' one point, the ``v1`` convention).
    """

    sigma: float
    centers: Array
    theta: Array
    bias: float
    dynamics: str = "single_integrator"
    dynamics_params: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    widths: Array | None = None
    barrier: BarrierPoints | None = None

    def __post_init__(self) -> None:
        try:
            dyn = make_dynamics(self.dynamics, **self.dynamics_params)
        except ValueError as exc:
            raise InvalidModel(str(exc)) from None
        dim = dyn.point_dim
        centers = np.asarray(self.centers, dtype=float)
        if centers.size and (centers.ndim != 2 or centers.shape[1] != dim):
            raise InvalidModel(
                f"centers must have {dim} coordinates each ({dyn.name} with "
                f"{dyn.state_dim} states reads h in {dim}-D), got shape {centers.shape}"
            )
        centers = centers.reshape(-1, dim)
        theta = np.asarray(self.theta, dtype=float).reshape(-1)
        if centers.shape[0] != theta.shape[0]:
            raise InvalidModel(f"{centers.shape[0]} centers but {theta.shape[0]} theta values")
        if not (np.isfinite(self.sigma) and self.sigma > 0):
            raise InvalidModel(f"sigma must be a positive number, got {self.sigma}")
        widths = (
            np.full(len(theta), float(self.sigma))
            if self.widths is None
            else np.asarray(self.widths, dtype=float).reshape(-1)
        )
        if widths.shape != theta.shape or not np.all(np.isfinite(widths) & (widths > 0)):
            raise InvalidModel(f"widths must be {len(theta)} positive numbers, one per centre")
        if not (
            np.all(np.isfinite(centers)) and np.all(np.isfinite(theta)) and np.isfinite(self.bias)
        ):
            raise InvalidModel("centers, theta and bias must be finite numbers")
        barrier = self.barrier or BarrierPoints.default_for(dyn)
        if dyn.name != "unicycle" and barrier.kind != "position":
            raise InvalidModel(f"{dyn.name} has no heading: its only barrier point is the position")
        if barrier.dim != dim:
            raise InvalidModel(f"barrier points have {barrier.dim} coordinates; h is {dim}-D here")
        for a in (centers, theta, widths):
            a.setflags(write=False)
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "widths", widths)
        object.__setattr__(self, "barrier", barrier)
        object.__setattr__(self, "bias", float(self.bias))
        object.__setattr__(self, "sigma", float(self.sigma))
        object.__setattr__(self, "dynamics_params", dyn.params())
        object.__setattr__(self, "_dynamics", dyn)

    @property
    def input(self) -> BarrierKind:
        """Which points ``h`` is kept non-negative at: ``position``, ``lookahead`` or
        ``footprint``."""
        return self.points.kind

    @property
    def points(self) -> BarrierPoints:
        """The barrier points (all of them: the filter keeps ``h >= level`` at each)."""
        assert self.barrier is not None
        return self.barrier

    @property
    def kernel_widths(self) -> Array:
        """``sigma_i`` of every centre: ``(c,)``."""
        assert self.widths is not None
        return self.widths

    def dynamics_model(self) -> ControlAffine:
        """The dynamics (with their parameters) ``h`` was learned for."""
        return self._dynamics  # type: ignore[attr-defined]

    @property
    def dim(self) -> int:
        """``d``: the coordinates of a point ``h`` is read at (2: the floor)."""
        return int(self.centers.shape[1])

    def h(self, points: ArrayLike) -> Array:
        """``h`` at points ``(k, d)`` (floor points ``(k, 2)`` for a planar robot): ``(k,)``."""
        p = self._points(points)
        out = np.empty(len(p))
        for rows in self._blocks(len(p)):
            phi = rbf_features(p[rows], self.centers, self.kernel_widths)
            out[rows] = phi @ self.theta + self.bias
        return out

    def grad(self, points: ArrayLike) -> Array:
        """``grad h`` at points ``(k, d)``: ``(k, d)``."""
        p = self._points(points)
        out = np.empty((len(p), self.dim))
        scale = self.theta / self.kernel_widths**2
        for rows in self._blocks(len(p)):
            w = rbf_features(p[rows], self.centers, self.kernel_widths) * scale
            out[rows] = w @ self.centers - w.sum(axis=1, keepdims=True) * p[rows]
        return out

    def require_planar(self, what: str) -> None:
        """Refuse (:class:`InvalidModel`) to do ``what`` with an ``h`` that is not on the floor:
        verification and the floor's drawing are planar."""
        if self.dim != 2:
            raise InvalidModel(
                f"{what} is planar (h on a floor); this model's h is {self.dim}-D "
                f"({self.dynamics} with {self.dim} coordinates): use casl view MODEL"
            )

    def _points(self, points: ArrayLike) -> Array:
        """``points`` as ``(k, d)``; a point of another dimension is refused, never cut."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        if p.shape[-1] != self.dim:
            raise InvalidModel(
                f"h is read at points of {self.dim} coordinates ({self.dynamics}); got "
                f"{p.shape[-1]} (states go to h_states)"
            )
        return p

    def _blocks(self, k: int) -> list[slice]:
        """``k`` points in blocks of about ``BLOCK_ENTRIES`` kernel entries each."""
        return row_blocks(k, max(1, BLOCK_ENTRIES // max(1, len(self.centers))))

    def h_and_grad(self, point: ArrayLike) -> tuple[float, Array]:
        """``h`` and ``grad h`` at one point ``(d,)``, sharing the kernel evaluation."""
        p = self._points(point)[0]
        d = self.centers - p
        s2 = self.kernel_widths**2
        w = np.exp(np.einsum("ij,ij->i", d, d) / (-2.0 * s2)) * self.theta
        return float(w.sum() + self.bias), (w / s2) @ d

    def barrier_points(self, states: ArrayLike) -> Array:
        """Every barrier point of states ``(k, n)``: ``(k, K, d)``."""
        return self.points.points(
            self.dynamics_model(), np.atleast_2d(np.asarray(states, dtype=float))
        )

    def h_barrier(self, states: ArrayLike) -> Array:
        """``h`` at every barrier point of states ``(k, n)``: ``(k, K)``."""
        pts = self.barrier_points(states)
        return self.h(pts.reshape(-1, self.dim)).reshape(pts.shape[:-1])

    def h_states(self, states: ArrayLike) -> Array:
        """The safety of states ``(k, n)``: the least ``h`` over their learned barrier points (for
        the wheelchair, the rim of its footprint), ``(k,)``."""
        return self.h_barrier(states)[:, self.points.learned].min(axis=1)

    def to_json_dict(self) -> dict[str, Any]:
        widths = self.kernel_widths
        return {
            "format": MODEL_FORMAT,
            "kernel": "rbf",
            "formula": FORMULA,
            "dynamics": self.dynamics,
            "dynamics_params": self.dynamics_params,
            "heading": HEADING_CONVENTION if self.dynamics == "unicycle" else None,
            "barrier": self.points.to_json_dict(),
            "sigma": self.sigma,
            **({"widths": widths.tolist()} if np.any(widths != self.sigma) else {}),
            "centers": self.centers.tolist(),
            "theta": self.theta.tolist(),
            "bias": self.bias,
            **self.info,
        }

    def save(self, path: str | Path) -> None:
        """Write the ``casl.model/v2`` JSON file (through a temporary file, so a crash never leaves
        half a model where a good one was)."""
        write_json(path, self.to_json_dict(), indent=1)

    @classmethod
    def from_json_dict(cls, data: Any) -> SafetyModel:
        """Validate a parsed ``casl.model/v2`` (or ``v1``) document."""
        if not isinstance(data, dict):
            raise InvalidModel("a casl model must be a JSON object")
        fmt = data.get("format")
        if fmt == "casl.model/v3":
            raise InvalidModel(
                "a casl.model/v3 file is a margins model (h over the clearance): read it with "
                "casl.load_model, and draw it on a world's floor with MarginModel.for_world"
            )
        if fmt not in (MODEL_FORMAT, MODEL_FORMAT_V1):
            raise InvalidModel(
                f"field 'format' must be {MODEL_FORMAT!r} (or {MODEL_FORMAT_V1!r}, or "
                f"'casl.model/v3' for a margins model), got {fmt!r}"
            )
        schema = _ModelFileV2 if fmt == MODEL_FORMAT else _ModelFileV1
        doc = validate_model_file(schema, data)
        return doc.to_model({k: v for k, v in data.items() if k not in schema.model_fields})


S = TypeVar("S", bound=BaseModel)


def validate_model_file(schema: type[S], data: Any) -> S:
    """``schema.model_validate(data)``, its first error said as an :class:`InvalidModel` that
    names the field (every model file version reads the same)."""
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        err = first_error(exc)
        where = err.where or "document"
        if err.kind == "missing":
            raise InvalidModel(f"missing field {where!r}") from None
        raise InvalidModel(f"field {where!r}: {err.message}") from None


_FILE = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)


class _ModelFileCommon(BaseModel):
    model_config = _FILE
    format: str
    kernel: Literal["rbf"]
    formula: str | None = None
    dynamics: str = "single_integrator"
    dynamics_params: dict[str, Any] = Field(default_factory=dict)
    sigma: float = Field(gt=0)
    centers: list[list[float]]
    theta: list[float]
    bias: float

    @model_validator(mode="after")
    def _shapes(self) -> _ModelFileCommon:
        if self.dynamics not in DYNAMICS:
            raise ValueError(
                f"unknown dynamics {self.dynamics!r}; expected one of {sorted(DYNAMICS)}"
            )
        if len(self.centers) != len(self.theta):
            raise ValueError(f"{len(self.centers)} centers but {len(self.theta)} theta values")
        if len({len(c) for c in self.centers}) > 1:
            raise ValueError("every centre must have the same number of coordinates")
        return self


class _ModelFileV1(_ModelFileCommon):
    """``casl.model/v1``: one width, ``h`` on the position or the look-ahead point."""

    input: Literal["position", "lookahead"] | None = None
    lookahead: float | None = Field(default=None, gt=0)

    def to_model(self, info: dict[str, Any]) -> SafetyModel:
        params = dict(self.dynamics_params)
        if self.lookahead is not None and self.dynamics == "unicycle":
            params.setdefault("lookahead", self.lookahead)
        return _build(self, params, None, None, info)


class _Barrier(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    kind: BarrierKind
    anchors: list[list[float]] = Field(min_length=1)
    rims: list[list[float]] = Field(min_length=1)
    learned: list[bool] = Field(min_length=1)
    rear: list[bool] | None = None

    @model_validator(mode="after")
    def _lengths(self) -> _Barrier:
        rear = self.rear if self.rear is not None else self.learned
        if not len(self.anchors) == len(self.rims) == len(self.learned) == len(rear) or not any(
            self.learned
        ):
            raise ValueError(
                "anchors, rims, learned and rear must have one entry per point, one learned at least"
            )
        return self

    def points(self) -> BarrierPoints:
        rear = None if self.rear is None else np.array(self.rear)
        return BarrierPoints(
            self.kind, np.array(self.anchors), np.array(self.rims), np.array(self.learned), rear
        )


class _ModelFileV2(_ModelFileCommon):
    """``casl.model/v2``: per-centre widths, barrier points on the body, a heading convention."""

    heading: str | None = None
    barrier: _Barrier
    widths: list[float] | None = None

    @model_validator(mode="after")
    def _conventions(self) -> _ModelFileV2:
        if self.dynamics == "unicycle" and self.heading != HEADING_CONVENTION:
            raise ValueError(
                f"the heading convention is {self.heading!r}; casl's unicycle uses "
                f"{HEADING_CONVENTION!r} (radians, anticlockwise from +x)"
            )
        if self.widths is not None and len(self.widths) != len(self.theta):
            raise ValueError(f"{len(self.widths)} widths for {len(self.theta)} centres")
        return self

    def to_model(self, info: dict[str, Any]) -> SafetyModel:
        return _build(self, dict(self.dynamics_params), self.widths, self.barrier, info)


def _build(
    doc: _ModelFileCommon,
    params: dict[str, Any],
    widths: list[float] | None,
    barrier: _Barrier | None,
    info: dict[str, Any],
) -> SafetyModel:
    return SafetyModel(
        sigma=doc.sigma,
        centers=np.array(doc.centers, dtype=float),
        theta=np.array(doc.theta, dtype=float),
        bias=doc.bias,
        dynamics=doc.dynamics,
        dynamics_params=params,
        info=info,
        widths=None if widths is None else np.array(widths, dtype=float),
        barrier=None if barrier is None else barrier.points(),
    )


def load_model(path: str | Path) -> SafetyModel:
    """Read and validate a positional ``casl.model/v2`` (or ``v1``) JSON file
    (:func:`casl.load_model` reads every version, the margins' ``v3`` too)."""
    return SafetyModel.from_json_dict(read_json(path, kind="model", error=InvalidModel))
