"""The assist's settings, :class:`FilterConfig`: its defaults are the measured best (the reasons in
``docs/worlds.md``), and ``SafetyFilter(model)`` with no other argument is exactly the assist the
app uses and ``casl evaluate`` reports."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from casl.core.dynamics import CHAIR_ACCEL, ControlAffine, Unicycle

# [1/s] with below_level="hold", how fast h may fall at the worst point: a rounding-sized rate,
# so that a row of h almost flat (floor far from every run, gradient ~1e-9) forbids nothing,
# where "hdot >= 0" exactly cut half of all inputs along the rounding's direction.
HOLD_SLACK = 1e-6
# halvings of the held step's fraction when FilterConfig.dt is set: the input kept is within
# 2^-12 (0.02 %) of the largest fraction of the solved one that keeps h at the next sample
SAMPLED_BISECTIONS = 12
# steer_when_held: a step that lets through at most this share of the asked forward speed holds
# the chair, and a turn rate of at most STRAIGHT_AHEAD [rad/s] asks none (the Forward key asks 0)
HELD_FORWARD_SHARE = 0.1
STRAIGHT_AHEAD = 0.1  # [rad/s]
# creep_speed [m/s]: below the level of a margins model, how fast the chair may still go on
# toward a surface (at 0.15 m/s, 2 of 5 episodes of a 0.3 m person were held at doorway's door)
CREEP_SPEED = 0.3
CHAIR_BRAKING = CHAIR_ACCEL


def held_speed(asked: float, creep_speed: float | None = None) -> float:
    """The forward speed [m/s] at or under which a step holds a chair asked ``asked`` forward:
    ``HELD_FORWARD_SHARE`` of it, and with a creep below the level (``creep_speed``) of the
    creep speed, since a chair let on at a creep is moving (``steer_when_held``; the app's
    readout reads the same)."""
    return HELD_FORWARD_SHARE * (
        min(asked, creep_speed) if creep_speed else asked
    )  # [m/s^2] the simulated chair's acceleration limit bounds its braking


class FilterConfig(BaseModel):
    """The assist's settings. Defaults: the measured best on the bundled worlds
    (``docs/worlds.md``).

    ``alpha``: class-K gain [1/s], how fast ``h`` may fall toward ``level``; ``recovery`` (with
    ``below_level="climb"`` only): the gain
    below the level [1/s], how fast ``h`` must climb back at a barrier point that is below it (the
    condition is ``hdot >= -phi(h - level)`` with the extended class-K function ``phi(s) = alpha s``
    for ``s >= 0``, ``recovery s`` below: inside the kept set only ``alpha`` matters; outside it,
    a gentler demand is one some input can meet far more often, so the assist still makes the
    least change there instead of falling back); ``level``: the level set kept invariant at every
    barrier point; ``turn_weight``: the cost of a change of turn rate
    [per rad/s] against a change of speed [per m/s] (unicycle), small so that a driver aimed at an
    obstacle is steered round it rather than stopped in front of it; ``braking``: the chair's
    braking [m/s^2] (unicycle): the assist drives no faster than the chair can stop from within
    its look-ahead, ``sqrt(2 braking lookahead)`` (0.95 m/s for the simulated chair, 1.5 m/s^2
    and 0.3 m), since it reads ``h`` no farther ahead; ``None``: no such limit.
    ``dt``: the single integrator's control period [s], ``None`` (the default): the condition
    in continuous time only. An input held for ``dt`` moves the single integrator exactly to
    ``x + dt u``, and from a step that is long against the kernel's width (held 0.2 s at the
    box's full 1.4 m/s, 0.28 m: three widths of the paper's fit) ``h`` at the next sample is far
    from its linearisation: the filter then also keeps ``h(x + dt u + o_k) >= h_k + dt min(d_k,
    0)`` at every barrier point (``h`` falls over the step no more than its row allows; where the
    row asks a climb, it may at least not fall), taking the largest fraction of the solved input
    that does (``u = 0`` always does; :mod:`casl.filter.points`).

    ``below_level``: what the assist asks at a barrier point already below the level.
    ``"hold"`` (the default): do not make it worse and let it get better. Such a point's ``h``
    may not fall (``hdot >= -HOLD_SLACK``, a rounding-sized rate) and may rise, so ``u = 0``
    always meets every row and the person's command is projected onto what is allowed rather
    than cut to zero; and the points carried ahead do not bind an input that does not drive
    forward (``v <= 0``: turning in place moves no part of the round chair, reversing is guarded
    by the rear points; with no rear points, ``v = 0`` only), so turning in place is never
    blocked. ``"climb"``: the former rule, ``h`` must climb back at ``recovery (level - h)``,
    which from a start in red or a chair pinned at a wall no bounded input may meet: the chair
    was held where it stood (issue 26; measured in ``docs/worlds.md``).

    ``front_level`` (with ``"hold"`` only): the level kept on the chair's own front rim, the
    footprint's rim points ahead of the heading: where driving forward lowers ``h`` at such a
    point, ``hdot >= -alpha (h - front_level)``, below ``front_level`` ``h`` may not fall there,
    and below 0 (floor the model calls unsafe: a start in red, where holding would trap the
    chair) the point binds nothing. Below the level the rows of the points carried ahead only
    keep their ``h`` from falling, and across a thin obstacle (a door frame's end) a forward
    turn slid those points along it while the chair's own rim, between them and the axle, drove
    into it. The rim's rows bound the speed alone (``c1 = 0``) and only forward, so turning and
    reversing stay as they were and ``u = 0`` still meets every row. ``None``: no rows on the
    chair's own front rim (the rule before; ``docs/worlds.md``).

    ``creep_speed`` (with ``"hold"``, unicycle, a margins model only: ``h`` read from the
    world's geometry, :mod:`casl.core.margin_model`): below the level the chair may still drive
    on toward a surface, at most ``creep_speed`` [m/s] where driving lowers a point's ``h``, and
    near ``h = 0`` ever slower, so ``{h >= 0}`` is still kept: a point's row is
    ``hdot >= -min(creep_speed |c_k0|, alpha h)`` where that asks less than the rule above. A
    margins model's level is the person's comfort, and its ``h = 0`` the closest they came in a
    run that succeeded: a door narrower than their comfortable margin is still one they have
    passed, and holding there kept a 0.3 m or 0.5 m person short of every door and corridor
    narrower than their margin (``bench/transfer.py``: goal 64 % in a world never driven). A
    positional ``h`` keeps the hold: its low ``h`` is floor nobody drove, not a margin.
    ``None``: hold below the level (the rule before; ``docs/margins.md``).

    ``steer_when_held`` (with ``"hold"``, unicycle only): where the person drives straight ahead
    (a turn rate of at most ``STRAIGHT_AHEAD``) and the step holds the chair (it lets through at
    most ``HELD_FORWARD_SHARE`` of the asked speed) with every barrier point at ``h >= 0`` (in
    the red the front rim's rows bind nothing, so a way out found there would be unguarded:
    steering there turned a repeat driver into a door frame's end), the chair turns on the spot
    toward the way
    out (:func:`casl.filter.way_out.way_out`: the nearest heading from which driving forward
    passes, a tie to the left) at half the filter's fastest turn, instead of standing still.
    Driving straight at a round patch of low ``h``, the points carried ahead to its left and right
    ask opposite turns, no forward input meets both, and the least change to a straight command is
    to stand still: a chair so held never gets round (the scripted reckless driver of ``casl
    evaluate``, which keeps aiming at the goal, stood 60 s there in 13 of 100 episodes of
    ``paper``). A person who turns is never overridden: their own turn passes as before. ``False``:
    stand still (the rule before; ``docs/worlds.md``)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    alpha: float = Field(default=2.0, gt=0, description="class-K gain [1/s]")
    recovery: float = Field(
        default=0.25,
        gt=0,
        description="class-K gain below the level [1/s]: how fast h must climb back (climb only)",
    )
    below_level: Literal["hold", "climb"] = Field(
        default="hold",
        description="below the level: hold (do not make it worse) or climb at the recovery rate",
    )
    level: float = Field(default=0.4, description="keep h >= level at every barrier point")
    front_level: float | None = Field(
        default=0.0,
        description="with hold: keep h >= front_level on the chair's own front rim; None: no rows there",
    )
    creep_speed: float | None = Field(
        default=CREEP_SPEED,
        gt=0,
        description="with hold, a margins model: below the level, the chair may still drive on "
        "toward a surface at up to this speed [m/s], h = 0 never crossed; None: hold there",
    )
    steer_when_held: bool = Field(
        default=True,
        description="with hold (unicycle): held while driving straight ahead, turn toward the "
        "way out instead of standing still",
    )
    turn_weight: float = Field(default=0.02, gt=0, description="unicycle: weight of omega vs v")
    braking: float | None = Field(
        default=CHAIR_BRAKING,
        gt=0,
        description="unicycle: the chair's braking [m/s^2]; top speed sqrt(2 braking lookahead)",
    )
    dt: float | None = Field(
        default=None,
        gt=0,
        description="single integrator: the control period [s] its input is held for; also keep "
        "the condition at the next sample, h(x + dt u) >= h + dt min(d, 0)",
    )

    def weights(self, dynamics: ControlAffine) -> tuple[float, ...]:
        """``W``'s diagonal for ``dynamics``: ``(1, turn_weight)`` for the unicycle, ones
        otherwise."""
        if isinstance(dynamics, Unicycle):
            return (1.0, self.turn_weight)
        return (1.0,) * dynamics.control_dim

    def top_speed(self, dynamics: ControlAffine) -> float | None:
        """The fastest forward speed the assist allows [m/s] (class docstring); ``None``: the
        dynamics' own."""
        if not isinstance(dynamics, Unicycle) or self.braking is None:
            return None
        return math.sqrt(2.0 * self.braking * dynamics.lookahead)
