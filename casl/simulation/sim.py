"""The simulated wheelchair: a unicycle with a round footprint driving in a :class:`casl.World`.

State ``x = (x, y, heading)`` [m, m, rad], input ``u = (v, omega)`` [m/s, rad/s]. Each
:meth:`Simulator.step` advances the simulation clock by ``dt`` seconds (never by wall time):

1. the command is clipped to the speed box ``[v_min, v_max] x [omega_min, omega_max]`` and then to
   what the acceleration limits allow from the previous input (``|dv| <= accel dt``,
   ``|d omega| <= omega_accel dt``); :meth:`Simulator.input_bounds` is that box, so a safety filter
   can plan inside it;
2. the pose follows the exact arc for the held input (:meth:`casl.Unicycle.step`);
3. if the footprint (a disc of ``radius``) meets an obstacle or the floor's edge during the step,
   the step is cut at the first contact, found by bisection on the arc: the run ends *on* the
   boundary (clearance in ``[0, 1e-9]`` m), never inside, the chair stops and ``outcome`` is
   ``"collision"``;
4. otherwise, a centre inside the goal disc ends the run with ``outcome == "goal"``;
5. otherwise, a run that has lasted ``time_limit`` simulated seconds ends with ``outcome ==
   "timeout"``: it reached neither the goal nor an obstacle (no success, no failure).

A run over (``done``) refuses further steps with :class:`casl.SimulationDone` until ``reset()``.
:func:`step_many` steps many simulators at once (the app's 50 Hz tick over every driving tab):
the arcs and clearances of all of them in one vectorised pass, the same result as each
:meth:`Simulator.step`.
:meth:`Simulator.to_demonstration` turns the run into a :class:`casl.Demonstration` of the unicycle
(states and applied inputs, sampled every ``dt``; the contact sample of a collision comes a
fraction of ``dt`` after the one before it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, model_validator

from casl.core.dynamics import CHAIR_ACCEL, Unicycle
from casl.core.errors import InvalidConfig, InvalidDemonstration, SimulationDone
from casl.core.kernel import Array
from casl.data.demonstrations import Demonstration, Label
from casl.data.rewards import clearance_reward
from casl.data.world import Pose, World

_CONTACT_TOL = 1e-9  # [m] how far above the surface a collided run may end
_SCAN = 1e-3  # [m] spacing of the contact scan along a step's arc


class WheelchairConfig(BaseModel):
    """The simulated chair: footprint, speed box, acceleration limits, barrier look-ahead."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    radius: float = Field(default=0.35, gt=0, description="footprint radius [m]")
    v_min: float = Field(default=-0.5, le=0, description="fastest reverse speed [m/s]")
    v_max: float = Field(default=1.2, gt=0, description="fastest forward speed [m/s]")
    omega_min: float = Field(default=-1.5, lt=0, description="fastest clockwise turn [rad/s]")
    omega_max: float = Field(default=1.5, gt=0, description="fastest anticlockwise turn [rad/s]")
    accel: float = Field(default=CHAIR_ACCEL, gt=0, description="|dv/dt| limit [m/s^2]")
    omega_accel: float = Field(default=5.0, gt=0, description="|d omega/dt| limit [rad/s^2]")
    lookahead: float = Field(default=0.3, gt=0, description="barrier point ahead of the axle [m]")

    @model_validator(mode="after")
    def _within(self) -> WheelchairConfig:
        if self.lookahead >= self.radius * 4:
            raise ValueError("lookahead should lie near the footprint (below 4 radii)")
        return self

    @property
    def u_min(self) -> Array:
        return np.array([self.v_min, self.omega_min])

    @property
    def u_max(self) -> Array:
        return np.array([self.v_max, self.omega_max])

    def dynamics(self) -> Unicycle:
        """The unicycle model with this chair's speed box, look-ahead and footprint."""
        return Unicycle(self.u_min, self.u_max, lookahead=self.lookahead, radius=self.radius)


@dataclass(frozen=True)
class StepResult:
    """What one :meth:`Simulator.step` did."""

    state: Array  # (3,) pose after the step
    u_applied: Array  # (2,) input actually applied (bounds and acceleration limits)
    t: float  # simulation time after the step [s]
    clearance: float  # footprint clearance after the step [m]; 0 at contact
    collided: bool
    reached_goal: bool
    done: bool


class Simulator:
    """Fixed-step wheelchair simulation in ``world`` (see the module docstring).

    ``dt``: integration step [s]; ``time_limit``: end the run (``outcome == "timeout"``) after
    this many simulated seconds, or never if None.
    """

    def __init__(
        self,
        world: World,
        config: WheelchairConfig | None = None,
        *,
        dt: float = 0.02,
        time_limit: float | None = None,
    ):
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidConfig(f"dt must be a positive number of seconds, got {dt}")
        if time_limit is not None and not time_limit > 0:
            raise InvalidConfig(f"time_limit must be positive, got {time_limit}")
        self.world = world
        self.config = config or WheelchairConfig()
        self.dt = float(dt)
        self.time_limit = time_limit
        self.dynamics = self.config.dynamics()
        cfg = self.config
        self._u_min, self._u_max = cfg.u_min, cfg.u_max
        self._reach = np.array([cfg.accel, cfg.omega_accel]) * self.dt
        self.reset(0)

    # ---- state ------------------------------------------------------------------------------

    def reset(self, start: int | Pose | ArrayLike = 0) -> Array:
        """Start a new run from the world's start number ``start``, a :class:`Pose` or ``(x, y,
        heading)``, at rest and at ``t = 0``; returns the state."""
        if isinstance(start, int | np.integer):
            if not 0 <= start < len(self.world.starts):
                raise InvalidConfig(
                    f"start {start} does not exist; {self.world.name} has {len(self.world.starts)}"
                )
            x = self.world.starts[int(start)].as_array()
        elif isinstance(start, Pose):
            x = start.as_array()
        else:
            x = np.asarray(start, dtype=float).reshape(3)
        clearance = self._footprint_clearance(x[None, :2])[0]
        if not (np.all(np.isfinite(x)) and clearance >= 0):
            raise InvalidConfig(
                f"start pose {x.tolist()} puts the chair inside an obstacle or off the floor "
                f"(footprint clearance {clearance:.3f} m)"
            )
        self._x = x
        self._u = np.zeros(2)
        self._t = 0.0
        self._outcome: str | None = None
        self._contact: Array | None = None
        # the run so far: states[i] (k, 3) and the input applied from it, controls[i] (k - 1, 2),
        # in arrays that double when full (the trail is read from them five times a second)
        self._states = np.empty((256, 3))
        self._controls = np.empty((256, 2))
        self._states[0] = x
        self._n = 1
        self._clearance = float(clearance)
        self._min_clearance = float(clearance)
        return x.copy()

    @property
    def state(self) -> Array:
        """``(x, y, heading)`` now."""
        return self._x.copy()

    @property
    def velocity(self) -> Array:
        """``(v, omega)`` applied during the last step (zero at rest and after a collision)."""
        return self._u.copy()

    @property
    def t(self) -> float:
        """Simulation time [s]."""
        return self._t

    @property
    def outcome(self) -> str | None:
        """``"collision"``, ``"goal"``, ``"timeout"`` (the time limit), or None while driving."""
        return self._outcome

    @property
    def done(self) -> bool:
        return self._outcome is not None

    @property
    def clearance(self) -> float:
        """Footprint clearance now [m]."""
        return self._clearance

    @property
    def min_clearance(self) -> float:
        """Smallest footprint clearance of the run so far [m]."""
        return self._min_clearance

    def input_bounds(self) -> tuple[Array, Array]:
        """``(u_lo, u_hi)``: the inputs the next step can apply (speed box and acceleration
        limits)."""
        lo = np.maximum(self._u_min, self._u - self._reach)
        hi = np.minimum(self._u_max, self._u + self._reach)
        return lo, np.maximum(lo, hi)

    # ---- stepping ---------------------------------------------------------------------------

    def _footprint_clearance(self, centers: Array) -> Array:
        return self.world.obstacle_distance(centers, self.config.radius)

    def step(self, u_command: ArrayLike) -> StepResult:
        """Apply ``u_command = (v, omega)`` for one step ``dt`` (see the module docstring)."""
        if self.done:
            raise SimulationDone(f"the run is over ({self._outcome}); call reset() to drive again")
        command = np.asarray(u_command, dtype=float).reshape(2)
        if not np.all(np.isfinite(command)):
            raise InvalidConfig(f"u_command must be finite, got {command.tolist()}")
        lo, hi = self.input_bounds()
        u = np.minimum(np.maximum(command, lo), hi)
        x0, dt = self._x, self.dt
        x1 = self.dynamics.step(x0, u, dt)
        c1 = float(self._footprint_clearance(x1[None, :2])[0])
        length = abs(u[0]) * dt  # arc length of the centre's path in this step
        fraction = 1.0
        # The clearance is 1-Lipschitz along the arc, so it cannot dip below zero inside the step
        # if c0 + c1 > length; otherwise scan the arc and bisect the first crossing.
        c0 = self._clearance
        if c1 < 0 or c0 + c1 <= length:
            fraction = self._first_contact(x0, u, length)
        collided = fraction < 1.0
        if collided:
            x1 = self.dynamics.step(x0, u, fraction * dt)
            c1 = float(self._footprint_clearance(x1[None, :2])[0])
        self._t += fraction * dt
        return self._commit(u, x1, c1, collided)

    def _commit(
        self, u: Array, x1: Array, c1: float, collided: bool, reached: bool | None = None
    ) -> StepResult:
        """Record the step to ``x1`` (clearance ``c1``) under ``u``; the outcome, if it ended.
        ``reached``: whether ``x1`` is in the goal, if the caller knows it already."""
        if self._n == len(self._states):
            self._states = np.concatenate([self._states, np.empty_like(self._states)])
            self._controls = np.concatenate([self._controls, np.empty_like(self._controls)])
        self._controls[self._n - 1] = u
        self._states[self._n] = x1
        self._n += 1
        self._x = x1
        self._clearance = c1
        self._min_clearance = min(self._min_clearance, c1)
        if collided:
            reached = False
            self._outcome = "collision"
            self._contact = self._touched(x1)
            self._u = np.zeros(2)
        else:
            self._u = u
            if reached is None:
                reached = bool(self.world.in_goal(x1[None, :2])[0])
            if reached:
                self._outcome = "goal"
            elif self.time_limit is not None and self._t >= self.time_limit - 1e-9:
                self._outcome = "timeout"
        return StepResult(
            state=x1.copy(),
            u_applied=u.copy(),
            t=self._t,
            clearance=c1,
            collided=collided,
            reached_goal=reached,
            done=self.done,
        )

    def _touched(self, x: Array) -> Array:
        """The point of the footprint's rim that touches the nearest surface at pose ``x``."""
        eps = 1e-5
        probe = x[:2] + np.array([[eps, 0.0], [-eps, 0.0], [0.0, eps], [0.0, -eps]])
        c = self.world.clearance(probe)
        away = np.array([c[0] - c[1], c[2] - c[3]])
        away /= max(float(np.hypot(*away)), 1e-12)
        return x[:2] - self.config.radius * away

    @property
    def contact(self) -> Array | None:
        """``(x, y)`` where the footprint touched something, if the run ended in a collision: the
        rim point facing the nearest surface (a bumper would report it)."""
        return None if self._contact is None else self._contact.copy()

    def _first_contact(self, x0: Array, u: Array, length: float) -> float:
        """Fraction of the step at the first contact (1.0 if none); the pose there is not inside."""
        n = max(2, math.ceil(length / _SCAN) + 1)
        s = np.linspace(0.0, 1.0, n + 1)[1:]
        poses = self.dynamics.step(
            np.broadcast_to(x0, (n, 3)), np.broadcast_to(u, (n, 2)), s * self.dt
        )
        inside = np.flatnonzero(self._footprint_clearance(poses[:, :2]) < 0)
        if len(inside) == 0:
            return 1.0
        hi = float(s[inside[0]])
        lo = float(s[inside[0] - 1]) if inside[0] > 0 else 0.0
        for _ in range(60):  # clearance(lo) >= 0 > clearance(hi)
            mid = 0.5 * (lo + hi)
            if self._footprint_clearance(self.dynamics.step(x0, u, mid * self.dt)[None, :2])[0] < 0:
                hi = mid
            else:
                lo = mid
            if (hi - lo) * length < _CONTACT_TOL:
                break
        return lo

    # ---- the run as data --------------------------------------------------------------------

    def trajectory(self) -> tuple[Array, Array]:
        """``(states (k, 3), controls (k, 2))`` of the run: ``controls[i]`` was applied from
        ``states[i]``; the last row's control is the chair's velocity at the end (zero after a
        collision)."""
        n = self._n
        states = self._states[:n].copy()
        controls = np.concatenate([self._controls[: n - 1], self._u[None]])
        return states, controls

    def path(self) -> Array:
        """The positions ``(k, 2)`` of the run so far (a view: read it, do not keep it)."""
        return self._states[: self._n, :2]

    def to_demonstration(
        self,
        id: str,
        *,
        reward: float | None = None,
        label: Label | None = None,
        **metadata: Any,
    ) -> Demonstration:
        """The run as a unicycle :class:`casl.Demonstration`.

        Without ``reward``, the paper's clearance rule (:func:`casl.clearance_reward`) gives the
        label and reward from the outcome and the run's minimum footprint clearance. ``metadata``
        (e.g. a driver's style) is stored with the world name, duration and clearance.
        """
        states, controls = self.trajectory()
        if len(states) < 2:
            raise InvalidDemonstration(
                "drive at least one step before saving the run", demonstration=id, field="states"
            )
        failed = self._outcome == "collision"
        if reward is None:
            rule = clearance_reward(self._min_clearance, failed)
            reward = rule.reward
            label = label or rule.label
        elif label is None:
            label = "failure" if failed else "safe"
        info = {
            "world": self.world.name,
            "duration": self._t,
            "min_clearance": max(self._min_clearance, 0.0),
            "wheelchair": self.config.model_dump(),
            **({"contact": self._contact.tolist()} if self._contact is not None else {}),
            **metadata,
        }
        return Demonstration(
            id=id,
            label=label,
            reward=float(reward),
            states=states,
            controls=controls,
            dt=self.dt,
            outcome=self._outcome,
            metadata=info,
        )


def step_many(sims: Sequence[Simulator], commands: ArrayLike) -> list[StepResult]:
    """Step every simulator in ``sims`` by its row of ``commands`` ``(k, 2)``: the same results
    as ``[s.step(u) for s, u in zip(sims, commands)]``, with the clipping, the arcs, the
    clearances and the goal tests of all of them in one vectorised pass (grouped by world and
    footprint). A step whose arc may touch something takes :meth:`Simulator.step`'s exact path
    (the contact scan). Raises as :meth:`Simulator.step` does, before any simulator has moved."""
    k = len(sims)
    if k == 0:
        return []
    U = np.asarray(commands, dtype=float).reshape(k, 2)
    for sim in sims:
        if sim.done:
            raise SimulationDone(f"the run is over ({sim.outcome}); call reset() to drive again")
        if type(sim.dynamics) is not Unicycle:
            raise InvalidConfig("step_many steps unicycle simulators only")
    if not np.all(np.isfinite(U)):
        raise InvalidConfig(f"u_command must be finite, got {U.tolist()}")
    prev = np.array([s._u for s in sims])
    lo = np.maximum(np.array([s._u_min for s in sims]), prev - np.array([s._reach for s in sims]))
    hi = np.maximum(
        lo,
        np.minimum(np.array([s._u_max for s in sims]), prev + np.array([s._reach for s in sims])),
    )
    U = np.minimum(np.maximum(U, lo), hi)
    dt = np.array([s.dt for s in sims])
    X1 = sims[0].dynamics.step(np.array([s._x for s in sims]), U, dt)
    C1 = np.empty(k)
    goal = np.empty(k, dtype=bool)
    groups: dict[tuple[int, float], list[int]] = {}
    for i, sim in enumerate(sims):
        groups.setdefault((id(sim.world), sim.config.radius), []).append(i)
    for (_, radius), rows in groups.items():
        world = sims[rows[0]].world
        C1[rows] = world.obstacle_distance(X1[rows, :2], radius)
        goal[rows] = world.in_goal(X1[rows, :2])
    out = []
    for i, sim in enumerate(sims):
        c1 = float(C1[i])
        length = abs(float(U[i, 0])) * sim.dt
        if c1 < 0 or sim._clearance + c1 <= length:  # it may touch: the exact path
            out.append(sim.step(U[i]))
            continue
        sim._t += sim.dt
        out.append(sim._commit(U[i].copy(), X1[i].copy(), c1, False, bool(goal[i])))
    return out


__all__ = ["Simulator", "StepResult", "WheelchairConfig", "step_many"]
