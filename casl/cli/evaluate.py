"""``casl evaluate MODEL.json --world NAME --episodes 100 --seed 0 [--json]``: closed-loop test.

Two drivers, each without and with the assist on the model: a reckless driver flat out for the
goal from random starts, and a repeat driver aimed from each failed run's start at the place it
crashed. Prints collision, repeat-collision and goal rates, time to goal, clearance, the
shared-control figures and the filter's latency (a table, or JSON with ``--json``). The assist is
``casl.SafetyFilter(model)``, the app's, unless ``--alpha``, ``--recovery``, ``--level``,
``--turn-weight`` or ``--braking`` change it. See :mod:`casl.assessment.evaluation`.
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace
from typing import TYPE_CHECKING

from casl.cli.arguments import number, seed, whole
from casl.cli.progress import Progress, add_quiet
from casl.core.errors import InvalidConfig, first_error

if TYPE_CHECKING:
    from casl.core.model import SafetyModel
    from casl.data.world import World

# casl.FilterConfig()'s, written out so that `casl evaluate --help` imports nothing heavy
# (tests/test_cli.py holds them to the library's)
_DEFAULTS = SimpleNamespace(alpha=2.0, recovery=0.25, level=0.4, turn_weight=0.02, braking=1.5)
MAX_EPISODES = 10_000
_EPISODES_WHY = "each is up to --time-limit of driving, four conditions: 10,000 take hours"
_GAIN = number(0.0, 1e3, "1/s: beyond, h may fall faster than one 10 ms step resolves", above=True)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="drive scripted drivers with and without the assist")
    p.add_argument("model", help="a casl.model/v2 (or v1) JSON file learned for the unicycle")
    p.add_argument(
        "--world", required=True, help="a bundled world name (paper, doorway, ...) or a world file"
    )
    p.add_argument(
        "--episodes",
        type=whole(1, MAX_EPISODES, _EPISODES_WHY),
        default=100,
        help="reckless episodes per condition (default 100)",
    )
    p.add_argument(
        "--repeat-episodes",
        type=whole(0, MAX_EPISODES, _EPISODES_WHY),
        help="repeat-driver episodes per condition (default: --episodes)",
    )
    p.add_argument(
        "--dataset", help="take the failed runs to repeat from this dataset, not the model file"
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--alpha",
        type=_GAIN,
        help=f"class-K gain of the assist (default {_DEFAULTS.alpha:g})",
    )
    p.add_argument(
        "--recovery",
        type=_GAIN,
        help=f"class-K gain below the level: how fast h must climb back (default {_DEFAULTS.recovery:g})",
    )
    p.add_argument(
        "--level",
        type=number(
            0.0, 1e6, "h < 0 is where the model says unsafe: a lower level lets the chair in"
        ),
        help=f"keep h >= LEVEL, at least 0 and below the model's highest h on the floor "
        f"(default {_DEFAULTS.level:g})",
    )
    p.add_argument(
        "--turn-weight",
        type=number(
            0.0, 1e3, "a turn a thousand times dearer than speed is never changed", above=True
        ),
        help=f"cost of turn-rate changes relative to speed changes (default {_DEFAULTS.turn_weight:g})",
    )
    p.add_argument(
        "--braking",
        type=_braking,
        default=_DEFAULTS.braking,
        help="the chair's braking [m/s^2]: the assist's top speed is sqrt(2 BRAKING lookahead); "
        f"'none': no such limit (default {_DEFAULTS.braking:g})",
    )
    p.add_argument(
        "--time-limit",
        type=number(0.0, 3600.0, "an hour of driving for one episode", above=True),
        default=60.0,
        help="seconds per episode (default 60)",
    )
    add_quiet(p)
    p.set_defaults(func=run)


def _braking(text: str) -> float | None:
    """``--braking``: a deceleration [m/s^2], or ``none``."""
    if text.strip().lower() == "none":
        return None
    try:
        float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'none', got {text!r}") from None
    return number(0.0, 100.0, "10 g: no wheelchair brakes harder", above=True)(text)


def _check_level(model: SafetyModel, world: World, level: float) -> None:
    """Refuse a level no floor reaches: the assist would hold the chair still everywhere."""
    import numpy as np

    xmin, xmax, ymin, ymax = world.bounds
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, 120), np.linspace(ymin, ymax, 120))
    highest = float(np.max(model.h(np.column_stack([gx.ravel(), gy.ravel()]))))
    if level >= highest:
        raise InvalidConfig(
            f"--level {level:g}: no floor of world {world.name!r} has h that high (at most "
            f"{highest:.2f}), so the assist would hold the chair still everywhere"
        )


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from casl.assessment.evaluation import evaluate, failures_in
    from casl.assessment.verification.checks import check_learned_in
    from casl.core.margin_model import load_model, on_floor
    from casl.data.demonstrations import load_dataset
    from casl.data.world import World
    from casl.filter import FilterConfig

    overrides = {
        k: v
        for k, v in {
            "alpha": args.alpha,
            "recovery": args.recovery,
            "level": args.level,
            "turn_weight": args.turn_weight,
        }.items()
        if v is not None
    }
    overrides["braking"] = args.braking
    try:
        filter_config = FilterConfig(**overrides)
    except ValidationError as exc:
        err = first_error(exc)
        name = "--" + str(err.loc[0]).replace("_", "-") if err.loc else "option"
        raise InvalidConfig(f"{name}: {err.message}") from None
    world = World.load(args.world)
    model = on_floor(load_model(args.model), world)  # a margins model: on this world's floor
    check_learned_in(model, world)  # as verify refuses a model of another world
    _check_level(model, world, filter_config.level)
    failures = None
    if args.dataset is not None:
        failures = failures_in(load_dataset(args.dataset), model)
    with Progress("episodes", quiet=args.quiet) as progress:
        report = evaluate(
            model,
            world,
            episodes=args.episodes,
            seed=args.seed,
            filter_config=filter_config,
            time_limit=args.time_limit,
            failures=failures,
            repeat_episodes=args.repeat_episodes,
            progress=progress,
        )
    print(report.to_json() if args.json else report.format())
    return 0
