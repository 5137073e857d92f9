"""Worlds the wheelchair drives in, and the ``casl.world/v1`` file format.

A world is a rectangular floor ``bounds = [xmin, xmax, ymin, ymax]`` in metres, obstacles, the
start poses and a round goal region. Obstacles are discriminated by ``"kind"``:

* ``circle``: ``center [x, y]``, ``radius``;
* ``rectangle``: ``center``, ``size [length, width]`` (along its own x and y), ``angle`` [rad];
* ``wall``: the segment ``start`` to ``end`` with ``thickness`` [m] and flat ends (a thin
rectangle).

A start is a pose ``{"x", "y", "heading"}`` (heading in rad from the +x axis); the goal is
``{"center", "radius"}``. ``fit`` holds recommended :class:`casl.FitConfig` overrides for models
learned in this world (e.g. a ``sigma`` suited to metres), kept as data: the world knows nothing
of the learner, and :func:`casl.fit_config_for` validates them where they are used. Example::

    {"format": "casl.world/v1", "name": "paper", "title": "One round obstacle",
     "bounds": [0, 8, 0, 8],
     "obstacles": [{"kind": "circle", "center": [4.0, 3.2], "radius": 0.8}],
     "starts": [{"x": 0.8, "y": 0.8, "heading": 0.7}],
     "goal": {"center": [7.2, 6.4], "radius": 0.5},
     "fit": {"sigma": 0.3}}

Geometry: :meth:`World.clearance` is the exact signed distance from points to the nearest obstacle
surface or floor edge (negative inside an obstacle or off the floor), vectorised over points and,
per obstacle kind, over obstacles. Where obstacles overlap, the value inside them is the depth in
the deepest one rather than the distance to the union's boundary; outside every obstacle it is
exact. The wheelchair's footprint of radius ``r`` touches something when ``clearance == r``
(:meth:`World.obstacle_distance`).

Bundled worlds ship inside the package as ``casl/worlds/NAME.json`` (package data, read through
:mod:`importlib.resources`, so an installed wheel finds them as a source checkout does):
``World.load("paper")`` or ``World.load("path/to/file.json")``; :func:`list_worlds` names them.
A malformed file raises :class:`casl.InvalidWorld` naming the field at fault.
"""

from __future__ import annotations

import math
import re
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from casl.core.errors import InvalidWorld, first_error
from casl.core.files import read_json, write_json
from casl.core.kernel import Array

WORLD_FORMAT: Literal["casl.world/v1"] = "casl.world/v1"
WORLDS_DIR: Traversable = resources.files("casl") / "worlds"  # the bundled ``NAME.json`` files

Point = tuple[float, float]
Positive = Annotated[float, Field(gt=0)]
_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Circle(BaseModel):
    """A round obstacle."""

    model_config = _STRICT
    kind: Literal["circle"] = "circle"
    center: Point
    radius: Positive


class Rectangle(BaseModel):
    """A rectangle of ``size = (length, width)`` centred on ``center``, turned by ``angle``
    [rad]."""

    model_config = _STRICT
    kind: Literal["rectangle"] = "rectangle"
    center: Point
    size: tuple[Positive, Positive]
    angle: float = 0.0


class Wall(BaseModel):
    """A straight wall from ``start`` to ``end``, ``thickness`` thick, with flat ends."""

    model_config = _STRICT
    kind: Literal["wall"] = "wall"
    start: Point
    end: Point
    thickness: Positive

    @model_validator(mode="after")
    def _has_length(self) -> Wall:
        if math.dist(self.start, self.end) <= 0:
            raise ValueError("start and end must differ (a wall needs a length)")
        return self

    def as_rectangle(self) -> Rectangle:
        (x0, y0), (x1, y1) = self.start, self.end
        return Rectangle(
            center=((x0 + x1) / 2, (y0 + y1) / 2),
            size=(math.dist(self.start, self.end), self.thickness),
            angle=math.atan2(y1 - y0, x1 - x0),
        )


Obstacle = Annotated[Circle | Rectangle | Wall, Field(discriminator="kind")]


class Pose(BaseModel):
    """A planar pose: position [m] and heading [rad] from the +x axis."""

    model_config = _STRICT
    x: float
    y: float
    heading: float = 0.0

    def as_array(self) -> Array:
        """``(x, y, heading)``: the unicycle state."""
        return np.array([self.x, self.y, self.heading])


class Goal(BaseModel):
    """The goal region: a disc. The chair has arrived when its centre is inside."""

    model_config = _STRICT
    center: Point
    radius: Positive


class World(BaseModel):
    """A floor with obstacles, start poses and a goal (see the module docstring)."""

    model_config = _STRICT

    format: Literal["casl.world/v1"] = WORLD_FORMAT
    name: str = Field(pattern=r"^[a-z0-9][a-z0-9_-]*$", max_length=64)
    title: str = ""
    description: str = ""
    bounds: tuple[float, float, float, float]
    obstacles: list[Obstacle] = Field(default_factory=list)
    starts: list[Pose] = Field(min_length=1)
    goal: Goal
    fit: dict[str, Any] = Field(default_factory=dict)

    _circles: Array = PrivateAttr()
    _radii: Array = PrivateAttr()
    _boxes: Array = PrivateAttr()  # (n, 2) centres
    _half: Array = PrivateAttr()  # (n, 2) half sizes
    _rot: Array = PrivateAttr()  # (n, 2, 2) world -> box frame

    @field_validator("bounds")
    @classmethod
    def _ordered_bounds(cls, value: tuple[float, float, float, float]) -> tuple[float, ...]:
        xmin, xmax, ymin, ymax = value
        if not (xmin < xmax and ymin < ymax):
            raise ValueError("must be [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax")
        return value

    def model_post_init(self, context: Any, /) -> None:
        circles = [o for o in self.obstacles if isinstance(o, Circle)]
        boxes = [
            o.as_rectangle() if isinstance(o, Wall) else o
            for o in self.obstacles
            if not isinstance(o, Circle)
        ]
        self._circles = np.array([c.center for c in circles], dtype=float).reshape(-1, 2)
        self._radii = np.array([c.radius for c in circles], dtype=float)
        self._boxes = np.array([b.center for b in boxes], dtype=float).reshape(-1, 2)
        self._half = np.array([b.size for b in boxes], dtype=float).reshape(-1, 2) / 2
        angle = np.array([b.angle for b in boxes], dtype=float)
        c, s = np.cos(angle), np.sin(angle)
        self._rot = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # R(-angle)

    @model_validator(mode="after")
    def _places_are_free(self) -> World:
        for i, start in enumerate(self.starts):
            if self.clearance([[start.x, start.y]])[0] <= 0:
                raise InvalidWorld(
                    "lies inside an obstacle or off the floor",
                    world=self.name,
                    field=f"starts[{i}]",
                )
        if self.clearance([self.goal.center])[0] <= 0:
            raise InvalidWorld(
                "the goal centre lies inside an obstacle or off the floor",
                world=self.name,
                field="goal.center",
            )
        return self

    def __eq__(self, other: object) -> bool:  # the cached geometry arrays are not compared
        return isinstance(other, World) and self.model_dump() == other.model_dump()

    __hash__ = None  # type: ignore[assignment]

    # ---- geometry -------------------------------------------------------------------------

    def clearance(self, points: ArrayLike, *, floor: bool = True) -> Array:
        """Signed distance [m] of points ``(k, 2)`` to the nearest obstacle or floor edge: ``(k,)``.

        Positive in free space, zero on a surface, negative inside an obstacle or off the floor.
        ``floor=False`` leaves the floor's edges out (``inf`` in a world without obstacles).
        """
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if floor:
            xmin, xmax, ymin, ymax = self.bounds
            out = np.minimum(
                np.minimum(p[:, 0] - xmin, xmax - p[:, 0]),
                np.minimum(p[:, 1] - ymin, ymax - p[:, 1]),
            )
            outside = np.hypot(
                np.maximum(np.maximum(xmin - p[:, 0], p[:, 0] - xmax), 0.0),
                np.maximum(np.maximum(ymin - p[:, 1], p[:, 1] - ymax), 0.0),
            )
            out = np.where(outside > 0, -outside, out)  # off the floor: minus the distance to it
        else:
            out = np.full(len(p), np.inf)
        if len(self._radii):
            d = p[:, None, :] - self._circles[None]
            out = np.minimum(
                out, (np.sqrt(np.einsum("kni,kni->kn", d, d)) - self._radii).min(axis=1)
            )
        if len(self._half):
            q = (
                np.abs(np.einsum("nij,knj->kni", self._rot, p[:, None, :] - self._boxes[None]))
                - self._half
            )
            outer = np.sqrt(np.einsum("kni,kni->kn", np.maximum(q, 0.0), np.maximum(q, 0.0)))
            inner = np.minimum(q.max(axis=2), 0.0)
            out = np.minimum(out, (outer + inner).min(axis=1))
        return out

    def obstacle_distance(self, points: ArrayLike, radius: float) -> Array:
        """Clearance [m] of discs of ``radius`` centred on ``points`` ``(k, 2)``: ``(k,)``; ``< 0``
        when a disc overlaps an obstacle or leaves the floor."""
        return self.clearance(points) - radius

    def in_goal(self, points: ArrayLike) -> np.ndarray:
        """Whether each point ``(k, 2)`` lies in the goal disc: ``(k,)`` booleans."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        return np.hypot(*(p - np.asarray(self.goal.center)).T) <= self.goal.radius

    @property
    def size(self) -> tuple[float, float]:
        """Floor width and depth [m]."""
        xmin, xmax, ymin, ymax = self.bounds
        return xmax - xmin, ymax - ymin

    # ---- files ----------------------------------------------------------------------------

    def to_json_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    def save(self, path: str | Path) -> None:
        """Write the ``casl.world/v1`` JSON file (atomically: see :mod:`casl.core.files`)."""
        write_json(path, self.to_json_dict(), indent=1)

    @classmethod
    def from_json_dict(cls, data: Any) -> World:
        """Validate a parsed ``casl.world/v1`` document; raises :class:`InvalidWorld`."""
        if not isinstance(data, dict):
            raise InvalidWorld("a casl world must be a JSON object")
        name = data.get("name") if isinstance(data.get("name"), str) else None
        if data.get("format") != WORLD_FORMAT:
            raise InvalidWorld(
                f"must be {WORLD_FORMAT!r}, got {data.get('format')!r}", world=name, field="format"
            )
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = first_error(exc)
            if isinstance(err.cause, InvalidWorld):
                raise err.cause from None
            raise InvalidWorld(
                err.message, world=name, field=_field_name(err.loc) or "document"
            ) from None

    @classmethod
    def load(cls, name_or_path: str | Path | Traversable) -> World:
        """A bundled world by name (``paper``, ``doorway``, ...) or a world file by path."""
        path: Path | Traversable = (
            Path(name_or_path) if isinstance(name_or_path, str) else name_or_path
        )
        if isinstance(name_or_path, str) and re.fullmatch(r"[a-z0-9][a-z0-9_-]*", name_or_path):
            bundled = WORLDS_DIR / f"{name_or_path}.json"
            if bundled.is_file() or not Path(name_or_path).exists():
                if not bundled.is_file():
                    known = ", ".join(list_worlds()) or "none"
                    raise InvalidWorld(f"no world called {name_or_path!r}; bundled worlds: {known}")
                path = bundled
        return cls.from_json_dict(read_json(path, kind="world", error=InvalidWorld))


def _field_name(loc: tuple[int | str, ...]) -> str:
    """``('obstacles', 1, 'circle', 'radius')`` -> ``obstacles[1].radius``."""
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif i > 0 and isinstance(loc[i - 1], int) and loc[0] == "obstacles" and i == 2:
            continue  # the discriminator tag pydantic inserts after the list index
        else:
            out += ("." if out else "") + part
    return out


def list_worlds() -> list[str]:
    """Names of the bundled worlds (``casl/worlds/*.json`` package data), sorted."""
    return sorted(
        p.name.removesuffix(".json")
        for p in WORLDS_DIR.iterdir()
        if p.is_file() and p.name.endswith(".json")
    )


__all__ = [
    "WORLDS_DIR",
    "WORLD_FORMAT",
    "Circle",
    "Goal",
    "Obstacle",
    "Pose",
    "Rectangle",
    "Wall",
    "World",
    "list_worlds",
]
