"""``casl evaluate MODEL.json --world NAME --episodes 100 --seed 0 [--json]``: closed-loop test.

A reckless driver heads straight for the goal from random starts, without and with the safety
filter on the model; prints collision and goal rates, time to goal, clearance, intervention and
filter latency for both (a table, or JSON with ``--json``). See :mod:`casl.evaluation`.
"""

from __future__ import annotations

import argparse

from casl.cli.arguments import seed
from casl.errors import InvalidConfig
from casl.evaluation import DEFAULT_ALPHA, DEFAULT_LEVEL, DEFAULT_WEIGHTS, evaluate
from casl.model import load_model
from casl.world import World


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="drive a reckless driver with and without the safety filter")
    p.add_argument("model", help="a casl.model/v1 JSON file learned for the unicycle")
    p.add_argument("--world", required=True, help="a bundled world name (paper, doorway, ...) or a world file")
    p.add_argument("--episodes", type=int, default=100, help="episodes per condition (default 100)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--alpha", type=float, default=DEFAULT_ALPHA, help=f"class-K gain of the filter (default {DEFAULT_ALPHA:g})")
    p.add_argument("--level", type=float, default=DEFAULT_LEVEL, help=f"keep h >= LEVEL (default {DEFAULT_LEVEL})")
    p.add_argument(
        "--turn-weight",
        type=float,
        default=DEFAULT_WEIGHTS[1],
        help=f"cost of turn-rate changes relative to speed changes (default {DEFAULT_WEIGHTS[1]})",
    )
    p.add_argument("--time-limit", type=float, default=60.0, help="seconds per episode (default 60)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise InvalidConfig(f"--episodes must be at least 1, got {args.episodes}")
    if not args.turn_weight > 0:
        raise InvalidConfig(f"--turn-weight must be positive, got {args.turn_weight}")
    model = load_model(args.model)
    world = World.load(args.world)
    report = evaluate(
        model,
        world,
        episodes=args.episodes,
        seed=args.seed,
        alpha=args.alpha,
        level=args.level,
        weights=(1.0, args.turn_weight),
        time_limit=args.time_limit,
    )
    print(report.to_json() if args.json else report.format())
    return 0
