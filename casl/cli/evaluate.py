"""``casl evaluate MODEL.json --world NAME --episodes 100 --seed 0 [--json]``: closed-loop test.

Two drivers, each without and with the assist on the model: a reckless driver flat out for the
goal from random starts, and a repeat driver aimed from each failed run's start at the place it
crashed. Prints collision, repeat-collision and goal rates, time to goal, clearance, the
shared-control figures and the filter's latency (a table, or JSON with ``--json``). The assist is
``casl.SafetyFilter(model)``, the app's, unless ``--alpha``, ``--recovery``, ``--level``,
``--turn-weight`` or ``--braking`` change it. See :mod:`casl.evaluation`.
"""

from __future__ import annotations

import argparse

from pydantic import ValidationError

from casl.cli.arguments import seed
from casl.demonstrations import load_dataset
from casl.errors import InvalidConfig, first_error
from casl.evaluation import evaluate, failures_in
from casl.filter import FilterConfig
from casl.margin_model import load_model, on_floor
from casl.world import World

_DEFAULTS = FilterConfig()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="drive scripted drivers with and without the assist")
    p.add_argument("model", help="a casl.model/v2 (or v1) JSON file learned for the unicycle")
    p.add_argument(
        "--world", required=True, help="a bundled world name (paper, doorway, ...) or a world file"
    )
    p.add_argument(
        "--episodes", type=int, default=100, help="reckless episodes per condition (default 100)"
    )
    p.add_argument(
        "--repeat-episodes",
        type=int,
        help="repeat-driver episodes per condition (default: --episodes)",
    )
    p.add_argument(
        "--dataset", help="take the failed runs to repeat from this dataset, not the model file"
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--alpha", type=float, help=f"class-K gain of the assist (default {_DEFAULTS.alpha:g})"
    )
    p.add_argument(
        "--recovery",
        type=float,
        help=f"class-K gain below the level: how fast h must climb back (default {_DEFAULTS.recovery:g})",
    )
    p.add_argument("--level", type=float, help=f"keep h >= LEVEL (default {_DEFAULTS.level:g})")
    p.add_argument(
        "--turn-weight",
        type=float,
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
        "--time-limit", type=float, default=60.0, help="seconds per episode (default 60)"
    )
    p.set_defaults(func=run)


def _braking(text: str) -> float | None:
    """``--braking``: a deceleration [m/s^2], or ``none``."""
    if text.strip().lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'none', got {text!r}") from None


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise InvalidConfig(f"--episodes must be at least 1, got {args.episodes}")
    if args.repeat_episodes is not None and args.repeat_episodes < 0:
        raise InvalidConfig(f"--repeat-episodes must not be negative, got {args.repeat_episodes}")
    if args.seed < 0:
        raise InvalidConfig(f"--seed must be a non-negative integer, got {args.seed}")
    if not args.time_limit > 0:
        raise InvalidConfig(f"--time-limit must be positive, got {args.time_limit}")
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
    failures = None
    if args.dataset is not None:
        failures = failures_in(load_dataset(args.dataset), model)
    report = evaluate(
        model,
        world,
        episodes=args.episodes,
        seed=args.seed,
        filter_config=filter_config,
        time_limit=args.time_limit,
        failures=failures,
        repeat_episodes=args.repeat_episodes,
    )
    print(report.to_json() if args.json else report.format())
    return 0
