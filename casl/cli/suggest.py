"""``casl suggest DATASET.json --world NAME [-k 3] [--seed 0] [--json]``: what to drive, compare
or rate next (:func:`casl.suggest`).

Fits the runs with the settings :func:`casl.fit_config_for` chooses (the app's), then prints one
suggestion a paragraph, best first; ``--json`` prints the ``casl.suggestions/v1`` document
(``docs/suggest.md``) instead. A world the runs were not driven in is refused in one line."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from casl.cli.arguments import seed, whole
from casl.cli.words import counted

if TYPE_CHECKING:
    from casl.active.suggest import Suggestion


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("suggest", help="suggest the next run to drive, or runs to compare or rate")
    p.add_argument("dataset", metavar="DATASET.json", help="a casl.dataset/v1 JSON file")
    p.add_argument(
        "--world",
        required=True,
        help="the world the runs were driven in (a bundled name or a file)",
    )
    p.add_argument(
        "-k",
        type=whole(1, 100, "each is read by a person; the app shows three"),
        default=3,
        help="how many suggestions, 1 to 100 (default 3)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the choice (default 0)")
    p.add_argument("--json", action="store_true", help="print casl.suggestions/v1 JSON")
    p.set_defaults(func=run)


def describe(s: Suggestion) -> str:
    """One suggestion as a line of what to do, then its reason."""
    if s.kind == "drive":
        assert s.start is not None and s.target is not None
        cx, cy = s.target.center
        what = (
            f"drive from ({s.start.x:.2f}, {s.start.y:.2f}) heading {s.start.heading:.2f} rad "
            f"to ({cx:.2f}, {cy:.2f}) +- {s.target.radius:.1f} m"
        )
    elif s.kind == "compare":
        what = (
            f"compare {s.runs[0]} (A) with {s.runs[1]} (B): {s.question} ({' / '.join(s.answers)})"
        )
    else:
        what = f"rate {s.runs[0]}"
    return f"{s.kind} [{s.score:.2f}]: {what}\n    {s.reason}"


def run(args: argparse.Namespace) -> int:
    from casl.active.suggest import suggest, suggestions_json
    from casl.data.demonstrations import load_dataset  # here: `casl suggest --help` stays quick
    from casl.data.world import World

    world = World.load(args.world)
    dataset = load_dataset(args.dataset)
    found = suggest(dataset, world, k=args.k, seed=args.seed)
    if args.json:
        doc = suggestions_json(
            found, world=world, seed=args.seed, k=args.k, runs=len(dataset.demonstrations)
        )
        print(json.dumps(doc, indent=1))
        return 0
    print(
        f"{counted(len(found), 'suggestion')} for {counted(len(dataset.demonstrations), 'run')} "
        f"in {world.name!r}:"
    )
    for s in found:
        print(describe(s))
    return 0
