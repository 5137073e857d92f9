"""A person-like driver on the app's keys, and what the assist does for them (issue 26, item 5).

    PYTHONPATH=. python3 bench/person.py [--worlds paper doorway ...] [--episodes 1] [--seed 0]
                           [--time-limit 90] [--no-failed-starts] [--below-level hold|climb]
                           [--runs 12] [--data-seeds 0 1 2] [--pinned 6] [--front-level none|0]
                           [--steer-when-held on|off] [--space floor|margins]
                           [--creep-speed 0.3|none]

The driver drives the way people drive the app, through the app's own code for it:

* **Keys, at the app's speeds.** It holds one of the app's keys (I forward, K reverse, J left,
  L right, U forward-left, O forward-right: :data:`KEYS`, as ``app/panels/drive.py`` binds them)
  or none. A held key sends a key-down and then the keyboard's auto-repeat (30 Hz after a 0.5 s
  delay), and only the last key pressed repeats. The events go into the app's
  :class:`app.drive.DriveInput` (its latches, turn taps and dead-man) on the simulation clock,
  and its command into the app's tab :class:`app.tabstate.TabState` (the *Top speed* slider's
  0.6 of the chair's fastest, turns at 0.8 of the fastest, 50 Hz, the assist within the chair's
  input bounds).
* **About 0.25 s of reaction delay**: it decides from where the chair was ``reaction`` ago.
* **Stray taps**: at ``stray_rate`` per second, a tap of J or L; the key it held stops repeating
  (as on a real keyboard) and it presses it again once it has reacted.
* **A known route**: the shortest route to the goal keeping ``margin`` of footprint clearance
  (:func:`casl.simulation.drivers.plan_route`, unbent), followed by aiming at the route ``lookahead`` ahead
  (:func:`casl.simulation.drivers.pursuit_command`'s bearing), turned into keys with some hysteresis: I when
  the aim is nearly ahead, U/O when it is off to one side, J/L when it is far off or behind.
* **When held for 3 s** (the chair moved under 5 cm and turned under 0.1 rad while it pressed a
  key): turn toward the route for 1 s, try forward for 1.5 s, turn the other way for 2 s, back up
  for 1 s, then drive on (:attr:`PersonStyle.recovery`); again if still held.

An :class:`Episode` ends at the goal, at a collision, *held* (no 0.3 m of progress along the route
in 20 s) or at ``time_limit`` (*timeout*). The same ``seed`` gives the same episode.

API, for other benches (``bench/transfer.py``)::

    from person import PersonStyle, drive, failed_starts, format_row, mark_repeats, report
    ep = drive(world, start, casl.SafetyFilter(model), seed=0)   # or None: no assist
    ep.outcome, ep.time, ep.path, ep.min_clearance, ep.held, ep.contact, ep.corrected
    mark_repeats(episodes, shown_contacts)         # sets ep.repeat
    print(format_row(report("paper", "on", assisted, unassisted)))

Run as a script: per world (:data:`bench_worlds.DRIVEN_WORLDS` by default), the model
``casl.fit(casl.scripted_dataset(world))`` (12 runs, seed 0, as ``bench/keys.py``), the person
from every world start and every failed run's start of that dataset, ``--episodes`` seeds each,
without and with ``casl.SafetyFilter(model)``: goals, held, collisions, repeat crashes (within
``casl.assessment.evaluation.REPEAT_RADIUS`` of a contact the model was shown), collisions with the
assist correcting at contact, and the median time to the goal against the unassisted run from the
same start and seed. The issue's targets (held <= 2 %, collisions <= 2 %, repeats 0, goal >= 90 %,
with the assist) are checked at the end, "NOT MET" where they are not.
"""

from __future__ import annotations

import argparse
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from bench_worlds import DRIVEN_WORLDS

import casl
from app.drive import DriveInput
from app.tabstate import TabState
from casl.assessment.evaluation import REPEAT_RADIUS, failures_of
from casl.data.world import Pose
from casl.filter import FilterConfig, SafetyFilter
from casl.simulation.drivers import plan_route

Outcome = Literal["goal", "collision", "held", "timeout"]
OUTCOMES: tuple[Outcome, ...] = ("goal", "collision", "held", "timeout")

# The app's keys (app/panels/drive.py HOTKEYS): key -> the directions it latches.
KEYS: dict[str, tuple[str, ...]] = {
    "I": ("forward",),
    "K": ("reverse",),
    "J": ("left",),
    "L": ("right",),
    "U": ("forward", "left"),
    "O": ("forward", "right"),
}
RECOVERY_KEYS = {"turn": "J", "forward": "I", "other way": "L", "back up": "K"}


@dataclass(frozen=True)
class PersonStyle:
    """How the person drives (see the module docstring); the defaults are the issue's."""

    reaction: float = 0.25  # [s] it acts on where the chair was this long ago
    stray_rate: float = 1 / 15  # stray J/L taps per second
    speed_fraction: float = 0.6  # the app's Top speed slider (its default)
    margin: float = 0.3  # [m] footprint clearance the known route keeps (an average driver)
    lookahead: float = 0.5  # [m] how far along the route it aims
    repeat_delay: float = 0.5  # [s] keyboard auto-repeat delay
    repeat_rate: float = 30.0  # [Hz] keyboard auto-repeat
    stuck_after: float = 3.0  # [s] held this long (moved < 5 cm, turned < 0.1 rad): recover
    recovery: tuple[tuple[str, float], ...] = (
        ("turn", 1.0),
        ("forward", 1.5),
        ("other way", 2.0),
        ("back up", 1.0),
    )
    held_window: float = 20.0  # [s] ...
    held_progress: float = 0.3  # [m] ... less progress than this in held_window: held


@dataclass
class Episode:
    """One drive: how it ended and what it did."""

    outcome: Outcome
    time: float  # [s] simulated, to the end
    path: np.ndarray  # (k, 3) poses
    min_clearance: float  # [m] least footprint clearance (World.clearance - radius)
    held: bool  # no held_progress of route progress in held_window
    contact: np.ndarray | None  # (x, y) where the footprint touched, if it collided
    start: Pose
    seed: int
    assisted: bool
    corrected: int = 0  # steps the assist changed the command
    steps: int = 0
    recoveries: int = 0  # times the held-recovery script ran
    corrected_at_contact: bool = False  # the assist was correcting in the step that collided
    repeat: bool = False  # set by mark_repeats(): within REPEAT_RADIUS of a shown contact


class _Keyboard:
    """One hand on the app's keys: the held key's key-down and auto-repeat, and taps, as events
    into a :class:`DriveInput` read on the simulation clock."""

    def __init__(self, style: PersonStyle):
        self.now = 0.0
        self.input = DriveInput(clock=lambda: self.now)
        self.style = style
        self.key: str | None = None
        self._next_repeat = math.inf

    def hold(self, key: str | None, t: float) -> None:
        if key == self.key:
            return
        self.key = key
        self._next_repeat = math.inf
        if key is not None:
            self._event(key, t)
            self._next_repeat = t + self.style.repeat_delay

    def tap(self, key: str, t: float) -> None:
        """A stray tap: a key-down of ``key``; the held key stops repeating (it is no longer
        the last pressed) until it is pressed again."""
        self._event(key, t)
        self.key = None
        self._next_repeat = math.inf

    def command(self, t: float) -> tuple[float, float]:
        """The auto-repeats up to ``t``, then the app's command at ``t``."""
        while self.key is not None and self._next_repeat <= t:
            self._event(self.key, self._next_repeat)
            self._next_repeat += 1.0 / self.style.repeat_rate
        self.now = t
        return self.input.command(t)

    def _event(self, key: str, t: float) -> None:
        self.now = t
        self.input.key(*KEYS[key])


def _aim_key(alpha: float, previous: str | None) -> str:
    """The key that steers toward an aim ``alpha`` [rad] off the heading (left positive), with
    hysteresis so the person holds a key rather than flicking between two."""
    a = abs(alpha)
    left = alpha > 0
    turning = previous in ("J", "L")
    diagonal = previous in ("U", "O")
    if a > 1.0 or (turning and a > 0.5):
        return "J" if left else "L"
    if a > 0.3 or (diagonal and a > 0.12):
        return "U" if left else "O"
    return "I"


def drive(
    world: casl.World,
    start: int | Pose | Sequence[float],
    assist: SafetyFilter | None,
    *,
    seed: int,
    time_limit: float = 90.0,
    style: PersonStyle | None = None,
) -> Episode:
    """One episode of the person from ``start`` (a world start's index, a :class:`Pose` or
    ``(x, y, heading)``), through the app's tab with ``assist`` on (or no assist)."""
    style = style or PersonStyle()
    rng = np.random.default_rng(seed)
    if isinstance(start, int | np.integer):
        pose = world.starts[int(start)]
    elif isinstance(start, Pose):
        pose = start
    else:
        x, y, heading = (float(v) for v in start)
        pose = Pose(x=x, y=y, heading=heading)
    tab = TabState(time_limit=time_limit)
    tab.change_world(world)
    tab.start_here(pose)
    tab.speed_fraction = style.speed_fraction
    if assist is not None:
        tab.set_filter(assist, "ready")
        tab.set_assist(True)
    tab.start_run()
    sim = tab.sim
    assert sim is not None
    radius = sim.config.radius
    route = plan_route(
        world, (pose.x, pose.y), world.goal.center, margin=style.margin, radius=radius
    )
    stations = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    keyboard = _Keyboard(style)
    seen: deque[tuple[float, np.ndarray]] = deque([(0.0, sim.state)])
    progress: deque[tuple[float, float]] = deque([(0.0, 0.0)])  # (t, best route station)
    best = 0.0
    j = 0
    key: str | None = None
    script: list[tuple[str, float]] = []  # the recovery's (key, until) still to do
    busy_until = 0.0  # after a stray tap, it has not yet reacted
    recoveries = corrected = steps = 0
    corrected_now = False
    held = False
    waiting = 0
    poses = [sim.state]
    outcome: Outcome | None = None
    dt = sim.dt
    while True:
        t = sim.t
        while len(seen) > 1 and seen[1][0] <= t - style.reaction:
            seen.popleft()
        x = seen[0][1]  # what the person has taken in
        window = route[j : j + 40]
        j += int(np.argmin(np.hypot(window[:, 0] - x[0], window[:, 1] - x[1])))
        if script:
            while script and script[0][1] <= t:
                script.pop(0)
        if not script and _stuck(poses, dt, style, t):
            recoveries += 1
            station = min(stations[j] + style.lookahead, stations[-1])
            aim = np.array([np.interp(station, stations, route[:, i]) for i in range(2)])
            bearing = math.atan2(aim[1] - x[1], aim[0] - x[0]) - x[2]
            alpha = (bearing + math.pi) % (2 * math.pi) - math.pi
            first, other = ("J", "L") if alpha >= 0 else ("L", "J")
            until = t
            for phase, length in style.recovery:
                until += length
                k = {"turn": first, "other way": other}.get(phase, RECOVERY_KEYS[phase])
                script.append((k, until))
        if t >= busy_until:
            if script:
                key = script[0][0]
            else:
                station = min(stations[j] + style.lookahead, stations[-1])
                aim = np.array([np.interp(station, stations, route[:, i]) for i in range(2)])
                bearing = math.atan2(aim[1] - x[1], aim[0] - x[0]) - x[2]
                alpha = (bearing + math.pi) % (2 * math.pi) - math.pi
                key = _aim_key(alpha, key)
            keyboard.hold(key, t)
        if rng.uniform() < style.stray_rate * dt:
            keyboard.tap("J" if rng.uniform() < 0.5 else "L", t)
            busy_until = t + style.reaction
        command = keyboard.command(t)
        report = tab.step(command, trail=False)
        if report is None:
            break
        if report.waiting:  # no command yet: the run's clock has not started
            waiting += 1
            if waiting > 250:
                held, outcome = True, "held"
                break
            continue
        steps += 1
        result = report.filter_result
        corrected_now = bool(result is not None and result.active)
        corrected += corrected_now
        seen.append((sim.t, sim.state))
        poses.append(seen[-1][1])
        s_here = stations[j]
        best = max(best, float(s_here))
        progress.append((sim.t, best))
        while len(progress) > 1 and progress[1][0] <= sim.t - style.held_window:
            progress.popleft()
        if sim.done:
            outcome = sim.outcome or "timeout"  # type: ignore[assignment]
            break
        if sim.t >= style.held_window and best - progress[0][1] < style.held_progress:
            held, outcome = True, "held"
            break
    states = sim.trajectory()[0]
    contact = sim.contact
    return Episode(
        outcome=outcome or "timeout",
        time=sim.t,
        path=states,
        min_clearance=float(np.min(world.clearance(states[:, :2])) - radius),
        held=held,
        contact=contact,
        start=pose,
        seed=seed,
        assisted=assist is not None,
        corrected=corrected,
        steps=steps,
        recoveries=recoveries,
        corrected_at_contact=outcome == "collision" and corrected_now,
    )


def _stuck(poses: list[np.ndarray], dt: float, style: PersonStyle, t: float) -> bool:
    """The chair moved under 5 cm and turned under 0.1 rad in the last ``stuck_after`` seconds."""
    back = round(style.stuck_after / dt)
    if t < style.stuck_after or len(poses) <= back:
        return False
    then, now = poses[-1 - back], poses[-1]
    turned = abs((now[2] - then[2] + math.pi) % (2 * math.pi) - math.pi)
    return bool(math.hypot(now[0] - then[0], now[1] - then[1]) < 0.05 and turned < 0.1)


def failed_starts(dataset: casl.Dataset) -> list[Pose]:
    """The start pose of each failed run of ``dataset``."""
    out = []
    for d in dataset.failures:
        s = d.states[0]
        out.append(Pose(x=float(s[0]), y=float(s[1]), heading=float(s[2]) if len(s) > 2 else 0.0))
    return out


def pinned_starts(world: casl.World, n: int, seed: int, radius: float = 0.35) -> list[Pose]:
    """``n`` poses of a chair pinned at a surface (an obstacle, a wall end, the floor's edge):
    footprint clearance 0.02-0.10 m, facing the nearest surface give or take 60 degrees, where
    the assist used to hold the chair (issue 26)."""
    rng = np.random.default_rng([seed, 26])
    xmin, xmax, ymin, ymax = world.bounds
    out: list[Pose] = []
    for _ in range(n * 2000):
        if len(out) == n:
            break
        p = rng.uniform([xmin, ymin], [xmax, ymax])
        c = float(world.obstacle_distance([p], radius)[0])
        if not 0.02 <= c <= 0.10 or world.in_goal([p])[0]:
            continue
        eps = 1e-4
        probe = p + np.array([[eps, 0], [-eps, 0], [0, eps], [0, -eps]])
        d = world.obstacle_distance(probe, radius)
        toward = math.atan2(-(d[2] - d[3]), -(d[0] - d[1]))
        out.append(Pose(x=float(p[0]), y=float(p[1]), heading=toward + rng.uniform(-1.05, 1.05)))
    return out


def mark_repeats(episodes: Sequence[Episode], shown: np.ndarray) -> None:
    """Set ``repeat`` on each collision within REPEAT_RADIUS of a contact in ``shown`` (k, 2)."""
    shown = np.asarray(shown, dtype=float).reshape(-1, 2)
    for e in episodes:
        e.repeat = bool(
            e.contact is not None
            and len(shown)
            and np.hypot(*(shown - e.contact).T).min() <= REPEAT_RADIUS
        )


@dataclass(frozen=True)
class Row:
    """One world and condition: counts over its episodes."""

    world: str
    assist: str
    n: int
    goals: int
    held: int
    collisions: int
    repeats: int
    timeouts: int
    corrected_at_contact: int
    time_ratio: float | None  # median assisted / unassisted time to the goal, same start and seed
    corrected: float  # share of steps corrected


def report(
    world: str, assist: str, episodes: Sequence[Episode], baseline: Sequence[Episode] | None = None
) -> Row:
    """The counts of ``episodes``; ``baseline``: the unassisted episodes, in the same order."""
    n = len(episodes)
    ratio = None
    if baseline is not None:
        pairs = [
            a.time / b.time
            for a, b in zip(episodes, baseline, strict=True)
            if a.outcome == "goal" and b.outcome == "goal"
        ]
        ratio = float(np.median(pairs)) if pairs else None
    steps = sum(e.steps for e in episodes)
    return Row(
        world=world,
        assist=assist,
        n=n,
        goals=sum(e.outcome == "goal" for e in episodes),
        held=sum(e.held for e in episodes),
        collisions=sum(e.outcome == "collision" for e in episodes),
        repeats=sum(e.repeat for e in episodes),
        timeouts=sum(e.outcome == "timeout" for e in episodes),
        corrected_at_contact=sum(e.corrected_at_contact for e in episodes),
        time_ratio=ratio,
        corrected=sum(e.corrected for e in episodes) / max(steps, 1),
    )


HEADER = (
    f"{'world':10} {'assist':6} {'goal':>9} {'held':>9} {'collisions':>11} {'repeats':>8} "
    f"{'timeout':>8} {'corr@hit':>8} {'time/unassisted':>16} {'corrected':>10}"
)


def format_row(r: Row) -> str:
    def pct(k: int) -> str:
        return f"{k}/{r.n} {100 * k / max(r.n, 1):3.0f}%"

    ratio = "-" if r.time_ratio is None else f"{r.time_ratio:.2f}x"
    return (
        f"{r.world:10} {r.assist:6} {pct(r.goals):>9} {pct(r.held):>9} {pct(r.collisions):>11} "
        f"{r.repeats:>8} {r.timeouts:>8} {r.corrected_at_contact:>8} {ratio:>16} "
        f"{100 * r.corrected:9.1f}%"
    )


def world_episodes(
    name: str,
    *,
    episodes: int,
    seed: int,
    time_limit: float,
    failed: bool = True,
    runs: int = 12,
    data_seed: int = 0,
    config: FilterConfig | None = None,
    pinned: int = 0,
    space: str | None = None,
) -> tuple[list[Episode], list[Episode]]:
    """The person on world ``name`` without and with the assist of the default fit of
    ``casl.scripted_dataset(world, n_runs=runs, seed=data_seed)`` (``config``: the assist's
    settings, its defaults if None; ``pinned``: also that many :func:`pinned_starts`;
    ``space``: the fit's ``FitConfig.space``, ``"margins"`` for the margins ``h`` of issue 25,
    None for the world's default)."""
    world = casl.World.load(name)
    dataset = casl.scripted_dataset(world, n_runs=runs, seed=data_seed)
    overrides = {"space": space} if space else None
    config_fit = casl.fit_config_for(dataset, world, overrides).config
    model = casl.fit(dataset, config_fit, worlds=[world]).model
    assist = SafetyFilter(model, world=world, config=config)
    starts: list[int | Pose] = list(range(len(world.starts)))
    if failed:
        starts += failed_starts(dataset)
    starts += pinned_starts(world, pinned, data_seed)
    off, on = [], []
    for i, start in enumerate(starts):
        for e in range(episodes):
            s = seed * 1000 + i * 10 + e
            off.append(drive(world, start, None, seed=s, time_limit=time_limit))
            on.append(drive(world, start, assist, seed=s, time_limit=time_limit))
    shown = np.array([f.contact for f in failures_of(model)]).reshape(-1, 2)
    mark_repeats(off, shown)
    mark_repeats(on, shown)
    return off, on


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="*", default=DRIVEN_WORLDS)
    parser.add_argument("--episodes", type=int, default=1, help="seeds per start")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-limit", type=float, default=90.0, help="seconds per episode")
    parser.add_argument("--no-failed-starts", action="store_true", help="world starts only")
    parser.add_argument(
        "--below-level",
        choices=["hold", "climb"],
        default=None,
        help="the assist's rule below its level (FilterConfig.below_level; default its default)",
    )
    parser.add_argument(
        "--pinned", type=int, default=0, help="also this many starts pinned at a surface per world"
    )
    parser.add_argument(
        "--front-level",
        default=None,
        help="the level kept on the chair's own front rim (FilterConfig.front_level; 'none': no "
        "rows there; default its default)",
    )
    parser.add_argument(
        "--steer-when-held",
        choices=["on", "off"],
        default=None,
        help="held straight ahead, the assist turns toward the way out "
        "(FilterConfig.steer_when_held; default its default)",
    )
    parser.add_argument(
        "--creep-speed",
        default=None,
        help="below the level of a margins model, the creep on toward a surface [m/s] "
        "(FilterConfig.creep_speed; 'none': hold; default its default)",
    )
    parser.add_argument(
        "--space",
        choices=["floor", "margins"],
        default=None,
        help="the fit's space (FitConfig.space): the positional h or the margins h of issue 25; "
        "default the world's",
    )
    parser.add_argument("--runs", type=int, default=12, help="scripted runs in each fit")
    parser.add_argument(
        "--data-seeds", nargs="*", type=int, default=[0], help="a fit per scripted dataset seed"
    )
    args = parser.parse_args()
    if not (math.isfinite(args.time_limit) and args.time_limit > 0) or args.episodes < 1:
        parser.error("--time-limit must be a positive number of seconds, --episodes at least 1")
    settings: dict[str, object] = {}
    if args.below_level:
        settings["below_level"] = args.below_level
    if args.front_level is not None:
        front = args.front_level.lower()
        settings["front_level"] = None if front == "none" else float(front)
    if args.steer_when_held is not None:
        settings["steer_when_held"] = args.steer_when_held == "on"
    if args.creep_speed is not None:
        creep = args.creep_speed.lower()
        settings["creep_speed"] = None if creep == "none" else float(creep)
    print(HEADER)
    total = {"n": 0, "goals": 0, "held": 0, "collisions": 0, "repeats": 0}
    for name, data_seed in ((n, s) for n in args.worlds for s in args.data_seeds):
        off, on = world_episodes(
            name,
            episodes=args.episodes,
            seed=args.seed,
            time_limit=args.time_limit,
            failed=not args.no_failed_starts,
            runs=args.runs,
            data_seed=data_seed,
            config=FilterConfig.model_validate(settings) if settings else None,
            pinned=args.pinned,
            space=args.space,
        )
        label = casl.World.load(name).name
        if len(args.data_seeds) > 1:
            label = f"{label}/{data_seed}"
        print(format_row(report(label, "off", off)), flush=True)
        row = report(label, "on", on, off)
        print(format_row(row), flush=True)
        for k in total:
            total[k] += getattr(row, k) if k != "n" else row.n
    n = max(total["n"], 1)
    checks = [
        ("held <= 2 %", total["held"] / n <= 0.02, f"{100 * total['held'] / n:.1f} %"),
        (
            "collisions <= 2 %",
            total["collisions"] / n <= 0.02,
            f"{100 * total['collisions'] / n:.1f} %",
        ),
        ("repeat crashes 0", total["repeats"] == 0, str(total["repeats"])),
        ("goal >= 90 %", total["goals"] / n >= 0.9, f"{100 * total['goals'] / n:.1f} %"),
    ]
    print(f"\nwith the assist, all worlds ({total['n']} episodes):")
    for what, ok, figure in checks:
        print(f"  {what:18} {figure:>8}  {'met' if ok else 'NOT MET'}")


if __name__ == "__main__":
    main()
