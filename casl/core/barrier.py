"""Where on the robot the safety value ``h`` is read: its *barrier points*.

``h`` is a function on the floor. A barrier point sits at a body-frame *anchor* ``a = (forward,
left)`` [m], turned with the heading, plus a *rim* offset ``w`` that stays fixed in the world
frame: ``p = (x, y) + R(heading) a + w``, moving with ``pdot = a(x) + B(x) u`` where the anchor's
rates come from :meth:`casl.ControlAffine.body_rates` (a world-frame offset adds nothing).

Kinds, for the round wheelchair (:meth:`BarrierPoints.footprint`, the default of a fit):

* **the footprint**: rim points of the chair's disc around the axle. They are the points the fit
  learns from (``learned``): a successful run vouches for all the floor its footprint covered, a
  failed one blames its leading rim. Their rim offsets are fixed in the world frame, so turning on
  the spot moves none of them, as it moves no part of a round chair (a rim that turned with the
  heading slides along itself under rotation, and the filter then sees a chair that only turns
  beside a wall moving into it: it wedged the chair in most time-outs of the first such filter).
  Their rates hold ``v`` only, so the filter uses them (``rear``) only where reversing would take
  them into lower ``h``, on the half behind the heading: driving forward, a rear point moves over
  floor the chair covers now (keeping them for forward motion pinned the chair wherever ``h`` is
  flat near the level). They stop the chair reversing into something; below the level a rear
  row forbids reversing and asks for no climb (asked to climb, a rim whose gradient lay across
  the heading needed more speed than the chair has, and the filter held it still for good);
* **the footprint carried ahead**: the same disc around the look-ahead point ``l`` ahead of the
  axle. Turning moves it sideways (``omega l``), so the filter can steer as well as brake, and it
  sees a wall ``l`` before the chair reaches it. Driving forward, the chair's front half goes
  where this disc has just been. The filter keeps all of it in ``{h >= level}``; the fit does not
  learn from it (it is not where the chair was). Keeping the front half of the footprint as well
  wedged the chair where a corridor of driven floor bends (measured: ``docs/worlds.md``);
* **the footprint carried halfway**: the same disc again, ``l / 2`` ahead. In a turn the axle
  runs inside the look-ahead point's path, so the chair's inner side sweeps floor that the disc
  carried ahead never covered (a car's inner rear wheel cutting a corner); this disc covers that
  side (``omega l / 2`` still steers it) and, with the other two, the floor the chair sweeps on
  its way to the look-ahead point. Without it, the side of a chair turning round the end of a
  partition touched it (the test world ``office``, measured: ``docs/worlds.md``).

The ``casl.model/v1`` kinds are one point: ``lookahead`` (the point ``l`` ahead, turning with the
chair) and ``position`` (the dynamics' own barrier point ``p(x)``: the position itself for the
single integrator, in ``R^n``; anchors and rims then have ``d = point_dim`` coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from casl.core.dynamics import ControlAffine, Unicycle
from casl.core.kernel import Array

BarrierKind = Literal["position", "lookahead", "footprint"]


@dataclass(frozen=True, eq=False)
class BarrierPoints:
    """``K`` barrier points: body-frame ``anchors (K, d)``, world-frame ``rims (K, d)``, which of
    them the fit learns from (``learned (K,)``), and which the filter uses only while their rim lies
    behind the heading (``rear (K,)``)."""

    kind: BarrierKind
    anchors: Array
    rims: Array
    learned: NDArray[np.bool_]
    rear: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        for name in ("anchors", "rims"):
            a = np.atleast_2d(np.asarray(getattr(self, name), dtype=float))
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        learned = np.asarray(self.learned, dtype=bool).reshape(-1)
        rear = (
            np.zeros(len(learned), bool)
            if self.rear is None
            else np.asarray(self.rear, dtype=bool).reshape(-1)
        )
        for flags in (learned, rear):
            flags.setflags(write=False)
        object.__setattr__(self, "learned", learned)
        object.__setattr__(self, "rear", rear)
        if (
            not (len(self.anchors) == len(self.rims) == len(learned) == len(rear) >= 1)
            or not learned.any()
            or self.anchors.shape[1] != self.rims.shape[1]
        ):
            raise ValueError(
                "barrier points need one anchor, rim, learned and rear flag each, one learned at least"
            )
        if not (np.all(np.isfinite(self.anchors)) and np.all(np.isfinite(self.rims))):
            raise ValueError("barrier points must be finite")

    def __len__(self) -> int:
        return len(self.anchors)

    @property
    def dim(self) -> int:
        """``d``: the coordinates of each point."""
        return int(self.anchors.shape[1])

    @classmethod
    def position(cls, dim: int = 2) -> BarrierPoints:
        """The dynamics' own barrier point, in ``dim`` coordinates."""
        return cls("position", np.zeros((1, dim)), np.zeros((1, dim)), np.ones(1, bool))

    @classmethod
    def lookahead(cls, dynamics: Unicycle) -> BarrierPoints:
        return cls(
            "lookahead", np.array([[dynamics.lookahead, 0.0]]), np.zeros((1, 2)), np.ones(1, bool)
        )

    @classmethod
    def footprint(cls, dynamics: Unicycle, n: int = 8) -> BarrierPoints:
        """``n`` rim points of the footprint, and the same ``n`` carried ``lookahead`` ahead and
        carried half as far (module docstring)."""
        angle = 2.0 * np.pi * np.arange(n) / n
        rim = dynamics.radius * np.column_stack([np.cos(angle), np.sin(angle)])
        ahead = np.repeat([0.0, dynamics.lookahead, dynamics.lookahead / 2], n)
        anchors = np.column_stack([ahead, np.zeros(3 * n)])
        learned = np.concatenate([np.ones(n, bool), np.zeros(2 * n, bool)])
        return cls("footprint", anchors, np.vstack([rim, rim, rim]), learned, rear=learned)

    @classmethod
    def default_for(cls, dynamics: ControlAffine) -> BarrierPoints:
        """The ``casl.model/v1`` convention: the dynamics' one default point."""
        if isinstance(dynamics, Unicycle):
            return cls.lookahead(dynamics)
        return cls.position(dynamics.point_dim)

    def only_learned(self) -> BarrierPoints:
        """The points the fit reads."""
        m = self.learned
        return BarrierPoints(
            self.kind, self.anchors[m], self.rims[m], m[m], np.zeros(int(m.sum()), bool)
        )

    @property
    def rear_flags(self) -> NDArray[np.bool_]:
        assert self.rear is not None
        return self.rear

    @property
    def radius(self) -> float:
        """The rim's radius (0 for one point)."""
        return float(np.max(np.linalg.norm(self.rims, axis=1)))

    def points(self, dynamics: ControlAffine, states: Array) -> Array:
        """The points at states ``(..., n)``: ``(..., K, d)``."""
        return dynamics.body_points(states, self.anchors) + self.rims

    def rates(self, dynamics: ControlAffine, states: Array) -> tuple[Array, Array]:
        """``(a, B)`` with ``pdot_k = a_k + B_k u``: ``(..., K, d)``, ``(..., K, d, m)``."""
        return dynamics.body_rates(states, self.anchors)

    def velocity(self, dynamics: ControlAffine, states: Array, controls: Array) -> Array:
        """``pdot_k`` under the controls: ``(..., K, d)``."""
        return dynamics.body_velocity(states, controls, self.anchors)

    def leading(self, states: Array, controls: Array) -> NDArray[np.bool_]:
        """``(k, K)``: which points face the direction of travel (all, for one point or no heading).

        A point leads when its rim offset has no component against the axle's velocity: the
        half of the footprint that moves into new floor."""
        if len(self) == 1 or self.kind != "footprint":
            return np.ones((len(states), len(self)), dtype=bool)
        sign = np.where(controls[:, :1] < 0, -1.0, 1.0)
        heading = sign * np.column_stack([np.cos(states[:, 2]), np.sin(states[:, 2])])  # (k, 2)
        along = heading @ self.rims.T  # (k, K)
        return along >= -1e-9 * max(self.radius, 1e-12)

    def foremost(self, dynamics: ControlAffine, state: Array, control: Array) -> Array:
        """The point farthest along the direction of travel at one sample: ``(d,)``."""
        pts = self.points(dynamics, state[None])[0]
        if len(self) == 1 or self.kind != "footprint":
            return pts[0]
        sign = -1.0 if control[0] < 0 else 1.0
        heading = sign * np.array([np.cos(state[2]), np.sin(state[2])])
        return pts[int(np.argmax(self.rims @ heading))]

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "anchors": self.anchors.tolist(),
            "rims": self.rims.tolist(),
            "learned": self.learned.tolist(),
            "rear": self.rear_flags.tolist(),
        }

    @classmethod
    def from_json_dict(cls, data: dict[str, Any]) -> BarrierPoints:
        return cls(
            data["kind"],
            np.array(data["anchors"], float),
            np.array(data["rims"], float),
            np.array(data["learned"], bool),
            np.array(data.get("rear", [False] * len(data["learned"])), bool),
        )


__all__ = ["BarrierKind", "BarrierPoints"]
