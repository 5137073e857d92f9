"""A person's safety as a margin to what is around the chair: ``h`` over the sensed clearance.

The positional ``h`` (:class:`casl.SafetyModel`) is a function on one world's floor: it says which
floor this person drove safely, so a new route or a new room is unknown floor. A person's safety
is a margin instead: how close to a wall, a door frame or a table they are willing to come. That
holds in any room. Here

    h(x) = min_k h_m(phi(p_k(x))),     phi(p) = clip(d_W(p), low, cap)

with ``p_k`` the learned barrier points of the chair (the rim of its round footprint,
:class:`casl.core.barrier.BarrierPoints`), ``d_W`` the world's signed clearance [m] at a point
(:meth:`casl.World.clearance`: what a range sensor on the rim reads) and

    h_m(s) = sum_i theta_i exp(-(s - c_i)^2 / (2 w^2)) + bias

an RBF on the clearance ``s`` with centres ``c_i`` every ``w`` from ``low`` to ``cap``. Every
constraint of the paper's program stays linear in ``theta`` (:mod:`casl.learner.margins`); the
barrier condition needs ``grad h = h_m'(s) grad d_W``, which the distance field gives. Beyond
``cap`` (the most room any successful run kept) more room changes nothing.

The feature is the clearance alone, not also the angle between the heading and the surface: the
chair is round and its rim offsets are fixed in the world frame, so turning in place moves no
rim point; ``h`` then cannot fall under a turn in place, which the assist must never block where
it cannot bring the chair nearer a surface. Which way the chair faces a surface still counts
where it should: the fit blames only the leading half of the rim, and the assist reads ``h``
ahead of the chair (the footprint carried ahead).

A :class:`MarginModel` is drawn on a world's floor as an ordinary positional
:class:`casl.SafetyModel` (:meth:`MarginModel.for_world`: least squares on a square lattice of
RBFs over the whole floor), so the compiled filter step, ``casl verify``, the floor drawing and
the suggestions read it unchanged. The file is ``casl.model/v3``; ``v1`` and ``v2`` files (the
positional models) still load with :func:`casl.load_model`.

With ``FitConfig.margin_residual`` a world the person drove may also carry a positional residual
``h_p`` (:attr:`MarginModel.residuals`), added to ``h_m`` on that world's floor only: a failure
at a spot with nothing near, which no clearance explains (``docs/margins.md``; off by default).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, model_validator

from casl.core.barrier import BarrierPoints
from casl.core.dynamics import HEADING_CONVENTION, ControlAffine, make_dynamics
from casl.core.errors import InvalidConfig, InvalidModel
from casl.core.files import read_json, write_json
from casl.core.kernel import Array
from casl.core.model import SafetyModel, validate_model_file

MARGIN_FORMAT = "casl.model/v3"
MARGIN_FORMULA = (
    "h(x) = min_k h_m(clip(clearance(p_k(x)), low, cap)) [+ h_p,W(p_k(x)) in a world W with a "
    "residual], h_m(s) = sum_i theta_i exp(-(s - c_i)^2 / (2 w^2)) + bias"
)
GRADIENT_STEP = 1e-5  # [m] central differences of the exact signed distance
FLOOR_SAMPLES_PER_WIDTH = 3  # target points per lattice step when drawing h on a floor
FLOOR_RIDGE = 1e-6  # relative ridge of the floor's least squares (keeps theta bounded)


def clearance_and_gradient(world: Any, points: ArrayLike) -> tuple[Array, Array]:
    """The signed clearance ``d_W`` [m] at points ``(k, 2)`` and its gradient ``(k, 2)``.

    The gradient is a central difference of :meth:`casl.World.clearance` (exact to about
    ``1e-10`` wherever the distance is smooth; on the ridge between two surfaces, the mean of the
    two sides)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    e = GRADIENT_STEP
    shifted = np.concatenate([p, p + (e, 0.0), p - (e, 0.0), p + (0.0, e), p - (0.0, e)])
    d = world.clearance(shifted).reshape(5, len(p))
    grad = np.column_stack([(d[1] - d[2]) / (2 * e), (d[3] - d[4]) / (2 * e)])
    return d[0], grad


@dataclass(frozen=True, eq=False)
class MarginModel:
    """``h`` over the clearance at the chair's barrier points (module docstring).

    ``centers`` ``(c,)`` [m of clearance] every ``width``; ``low`` and ``cap`` clip the clearance;
    ``barrier``: the chair's barrier points (the footprint); ``worlds``: the worlds whose runs it
    was learned from; ``floor_width``: the lattice width [m] of :meth:`for_world`;
    ``residuals``: by world name, a positional :class:`casl.SafetyModel` ``h_p`` added to ``h_m``
    on that world's floor (``FitConfig.margin_residual``: what belongs to a place, a spot that
    felt unsafe with nothing near; no other world has it).
    """

    centers: Array
    theta: Array
    width: float
    bias: float
    low: float
    cap: float
    dynamics: str
    dynamics_params: dict[str, Any]
    barrier: BarrierPoints
    worlds: tuple[str, ...] = ()
    floor_width: float = 0.1
    info: dict[str, Any] = field(default_factory=dict)
    residuals: dict[str, SafetyModel] = field(default_factory=dict)

    def __post_init__(self) -> None:
        centers = np.asarray(self.centers, dtype=float).reshape(-1)
        theta = np.asarray(self.theta, dtype=float).reshape(-1)
        if centers.shape != theta.shape or len(theta) == 0:
            raise InvalidModel(f"{centers.size} centres but {theta.size} theta values")
        numbers = (self.width, self.bias, self.low, self.cap, self.floor_width)
        if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(theta))) or not all(
            math.isfinite(v) for v in numbers
        ):
            raise InvalidModel("centres, theta, width, bias, low, cap must be finite numbers")
        if not (self.width > 0 and self.floor_width > 0 and self.low < self.cap):
            raise InvalidModel("width and floor_width must be positive and low below cap")
        try:
            dyn = make_dynamics(self.dynamics, **self.dynamics_params)
        except ValueError as exc:
            raise InvalidModel(str(exc)) from None
        for a in (centers, theta):
            a.setflags(write=False)
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "worlds", tuple(self.worlds))
        object.__setattr__(self, "residuals", dict(self.residuals))
        for name, residual in self.residuals.items():
            if not isinstance(residual, SafetyModel) or residual.dim != 2:
                raise InvalidModel(f"the residual of world {name!r} is no planar SafetyModel")
        object.__setattr__(self, "dynamics_params", dyn.params())
        object.__setattr__(self, "_dynamics", dyn)
        object.__setattr__(self, "_floors", {})
        object.__setattr__(self, "_floors_lock", threading.Lock())

    def __getstate__(self) -> dict[str, Any]:
        # A lock does not pickle (a fit runs in the app's solver process): the floors drawn
        # so far go along, the lock is made anew.
        state = self.__dict__.copy()
        state.pop("_floors_lock", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "_floors_lock", threading.Lock())

    # ---- h over the clearance ---------------------------------------------------------------

    @property
    def input(self) -> str:
        """``"margins"``: what ``h`` is read from (a positional model says its barrier kind)."""
        return "margins"

    @property
    def points(self) -> BarrierPoints:
        return self.barrier

    def dynamics_model(self) -> ControlAffine:
        return self._dynamics  # type: ignore[attr-defined]

    def feature(self, clearance: ArrayLike) -> Array:
        """``phi``: the clearance clipped to ``[low, cap]``."""
        return np.clip(np.atleast_1d(np.asarray(clearance, dtype=float)), self.low, self.cap)

    def h_margin(self, clearance: ArrayLike) -> Array:
        """``h_m`` at clearances [m] ``(k,)`` (clipped to ``[low, cap]``)."""
        s = self.feature(clearance)
        return _psi(s, self.centers, self.width) @ self.theta + self.bias

    def slope(self, clearance: ArrayLike) -> Array:
        """``d h_m / d clearance`` at clearances ``(k,)``: 0 where the clearance is clipped."""
        d = np.atleast_1d(np.asarray(clearance, dtype=float))
        s = self.feature(d)
        inside = (d > self.low) & (d < self.cap)
        return np.where(inside, _dpsi(s, self.centers, self.width) @ self.theta, 0.0)

    def h(self, world: Any, points: ArrayLike) -> Array:
        """``h`` at floor points ``(k, 2)`` of ``world``: ``(k,)``, its residual included."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        h = self.h_margin(world.clearance(p))
        residual = self.residuals.get(world.name)
        return h if residual is None else h + residual.h(p)

    def grad(self, world: Any, points: ArrayLike) -> Array:
        """``grad h`` at floor points ``(k, 2)`` of ``world``: ``(k, 2)``."""
        d, g = clearance_and_gradient(world, points)
        grad = self.slope(d)[:, None] * g
        residual = self.residuals.get(world.name)
        return grad if residual is None else grad + residual.grad(np.asarray(points, float))

    def without_residuals(self) -> MarginModel:
        """The same margins with no positional residual (what carries to any world)."""
        return replace(self, residuals={}) if self.residuals else self

    def h_states(self, world: Any, states: ArrayLike) -> Array:
        """The safety of states ``(k, n)`` in ``world``: the least ``h`` over the learned
        barrier points (the rim of the footprint), ``(k,)``."""
        x = np.atleast_2d(np.asarray(states, dtype=float))
        learned = self.barrier.only_learned()
        pts = learned.points(self.dynamics_model(), x)
        return self.h(world, pts.reshape(-1, 2)).reshape(pts.shape[:-1]).min(axis=1)

    def clearance_at(self, level: float = 0.0) -> float | None:
        """The clearance [m] where ``h_m`` first reaches ``level`` from below (``0``: the
        person's learned margin), to a millimetre; ``None`` if it never does in ``[low, cap]``."""
        s = np.arange(self.low, self.cap + 1e-4, 1e-3)
        above = self.h_margin(s) >= level
        if not above.any():
            return None
        return float(s[int(np.argmax(above))])

    # ---- on one world's floor --------------------------------------------------------------

    def for_world(self, world: Any) -> SafetyModel:
        """``h`` on ``world``'s floor as a positional :class:`casl.SafetyModel` (module
        docstring), computed once per world and kept."""
        key = (world.name, world.model_dump_json())
        with self._floors_lock:  # type: ignore[attr-defined]
            cached = self._floors.get(key)  # type: ignore[attr-defined]
            if cached is None:
                cached = self._floor_model(world)
                self._floors[key] = cached  # type: ignore[attr-defined]
        return cached

    def _floor_model(self, world: Any) -> SafetyModel:
        sigma = self.floor_width
        xmin, xmax, ymin, ymax = world.bounds
        pad = 3.0 * sigma
        cx = np.arange(xmin - pad, xmax + pad + 1e-9, sigma)
        cy = np.arange(ymin - pad, ymax + pad + 1e-9, sigma)
        step = sigma / FLOOR_SAMPLES_PER_WIDTH
        gx = np.arange(cx[0], cx[-1] + 1e-9, step)
        gy = np.arange(cy[0], cy[-1] + 1e-9, step)
        grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
        bias = float(self.h_margin(self.low)[0])  # off the floor, far from the lattice
        target = (self.h(world, grid) - bias).reshape(len(gx), len(gy))
        grid_theta = _tensor_least_squares(gx, gy, cx, cy, sigma, target)
        centers = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1).reshape(-1, 2)
        evidence = self.info.get("evidence", {}).get("failures", [])
        info = {
            "fit": self.info.get("fit", {}),
            "evidence": {"failures": [f for f in evidence if f.get("world") == world.name]},
            "margins": {
                "format": MARGIN_FORMAT,
                "world": world.name,
                "learned_from": list(self.worlds),
                "margin": self.clearance_at(0.0),
                "highest": float(self.h_margin(self.cap)[0]),  # h with the most room
                "residual": world.name in self.residuals,
            },
        }
        return SafetyModel(
            sigma=sigma,
            centers=centers,
            theta=grid_theta.reshape(-1),
            bias=bias,
            dynamics=self.dynamics,
            dynamics_params=self.dynamics_params,
            info=info,
            barrier=self.barrier,
        )

    def describe_origin(self) -> str:
        """Whose runs ``h`` comes from, in words: ``from your runs in paper and doorway``."""
        if not self.worlds:
            return "from your runs"
        names = list(self.worlds)
        joined = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
        return f"from your runs in {joined}"

    # ---- the file --------------------------------------------------------------------------

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "format": MARGIN_FORMAT,
            "kernel": "rbf",
            "formula": MARGIN_FORMULA,
            "features": {"kind": "clearance", "low": self.low, "cap": self.cap, "unit": "m"},
            "dynamics": self.dynamics,
            "dynamics_params": self.dynamics_params,
            "heading": HEADING_CONVENTION if self.dynamics == "unicycle" else None,
            "barrier": self.barrier.to_json_dict(),
            "width": self.width,
            "centers": self.centers.tolist(),
            "theta": self.theta.tolist(),
            "bias": self.bias,
            "worlds": list(self.worlds),
            "floor_width": self.floor_width,
            **(
                {"residuals": {n: m.to_json_dict() for n, m in self.residuals.items()}}
                if self.residuals
                else {}
            ),
            **self.info,
        }

    def save(self, path: str | Path) -> None:
        """Write the ``casl.model/v3`` JSON file (through a temporary file)."""
        write_json(path, self.to_json_dict(), indent=1)

    @classmethod
    def from_json_dict(cls, data: Any) -> MarginModel:
        """Validate a parsed ``casl.model/v3`` document."""
        doc = validate_model_file(_MarginFile, data)
        extra = {k: v for k, v in data.items() if k not in _MarginFile.model_fields}
        return cls(
            centers=np.array(doc.centers, dtype=float),
            theta=np.array(doc.theta, dtype=float),
            width=doc.width,
            bias=doc.bias,
            low=doc.features.low,
            cap=doc.features.cap,
            dynamics=doc.dynamics,
            dynamics_params=dict(doc.dynamics_params),
            barrier=BarrierPoints.from_json_dict(doc.barrier),
            worlds=tuple(doc.worlds),
            floor_width=doc.floor_width,
            info=extra,
            residuals={n: SafetyModel.from_json_dict(m) for n, m in doc.residuals.items()},
        )


def _psi(s: Array, centers: Array, width: float) -> Array:
    """``exp(-(s - c_i)^2 / (2 w^2))``: ``(k, c)``."""
    return np.exp(-((np.asarray(s)[:, None] - centers[None]) ** 2) / (2.0 * width**2))


def _dpsi(s: Array, centers: Array, width: float) -> Array:
    """``d psi_i / ds``: ``(k, c)``."""
    diff = np.asarray(s)[:, None] - centers[None]
    return -diff / width**2 * np.exp(-(diff**2) / (2.0 * width**2))


def _tensor_least_squares(
    gx: Array, gy: Array, cx: Array, cy: Array, sigma: float, target: Array
) -> Array:
    """``Theta`` minimising ``|E_x Theta E_y' - T|^2 + ridge |Theta|^2`` for Gaussians of width
    ``sigma`` on the lattice ``cx x cy`` and the target ``T`` on the grid ``gx x gy``.

    The features factor over the axes, so the normal equations are a Kronecker product and are
    solved exactly through the two small eigendecompositions (milliseconds for a whole room)."""
    ex = np.exp(-((gx[:, None] - cx[None]) ** 2) / (2 * sigma**2))
    ey = np.exp(-((gy[:, None] - cy[None]) ** 2) / (2 * sigma**2))
    ax, qx = np.linalg.eigh(ex.T @ ex)
    ay, qy = np.linalg.eigh(ey.T @ ey)
    ridge = FLOOR_RIDGE * float(ax.max() * ay.max())
    rhs = qx.T @ (ex.T @ target @ ey) @ qy
    return qx @ (rhs / (np.maximum(ax, 0.0)[:, None] * np.maximum(ay, 0.0)[None] + ridge)) @ qy.T


class _Features(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    kind: Literal["clearance"]
    low: float
    cap: float
    unit: Literal["m"] = "m"

    @model_validator(mode="after")
    def _ordered(self) -> _Features:
        if not self.low < self.cap:
            raise ValueError("low must be below cap")
        return self


class _MarginFile(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)
    format: Literal["casl.model/v3"]
    kernel: Literal["rbf"]
    formula: str | None = None
    features: _Features
    dynamics: Literal["unicycle"]
    dynamics_params: dict[str, Any] = Field(default_factory=dict)
    heading: str | None = None
    barrier: dict[str, Any]
    width: float = Field(gt=0)
    centers: list[float] = Field(min_length=1)
    theta: list[float] = Field(min_length=1)
    bias: float
    worlds: list[str] = Field(default_factory=list)
    floor_width: float = Field(default=0.1, gt=0)
    # by world name, a casl.model/v2 document: the positional residual on that world's floor
    residuals: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _shapes(self) -> _MarginFile:
        if len(self.centers) != len(self.theta):
            raise ValueError(f"{len(self.centers)} centers but {len(self.theta)} theta values")
        if self.heading != HEADING_CONVENTION:
            raise ValueError(
                f"the heading convention is {self.heading!r}; casl's unicycle uses "
                f"{HEADING_CONVENTION!r} (radians, anticlockwise from +x)"
            )
        try:
            BarrierPoints.from_json_dict(self.barrier)
        except (KeyError, ValueError, TypeError) as exc:
            raise ValueError(f"barrier: {exc}") from None
        return self


AnyModel = SafetyModel | MarginModel


def on_floor(model: AnyModel, world: Any | None) -> SafetyModel:
    """The positional model the assist, the drawing and the verification read in ``world``: a
    :class:`SafetyModel` itself, or a :class:`MarginModel` drawn on ``world``'s floor."""
    if isinstance(model, SafetyModel):
        return model
    if world is None:
        raise InvalidConfig(
            "a margins model (casl.model/v3) reads h from the world's geometry: give the world "
            "the chair is in"
        )
    return model.for_world(world)


def load_model(path: str | Path) -> AnyModel:
    """Read and validate a model file of any version: ``casl.model/v3`` (a
    :class:`MarginModel`), ``v2`` or ``v1`` (a positional :class:`casl.SafetyModel`)."""
    data = read_json(path, kind="model", error=InvalidModel)
    if isinstance(data, dict) and data.get("format") == MARGIN_FORMAT:
        return MarginModel.from_json_dict(data)
    return SafetyModel.from_json_dict(data)


def model_from_json_dict(data: Any) -> AnyModel:
    """:func:`load_model` for a parsed document."""
    if isinstance(data, dict) and data.get("format") == MARGIN_FORMAT:
        return MarginModel.from_json_dict(data)
    return SafetyModel.from_json_dict(data)


__all__ = [
    "MARGIN_FORMAT",
    "AnyModel",
    "MarginModel",
    "clearance_and_gradient",
    "load_model",
    "model_from_json_dict",
    "on_floor",
]
