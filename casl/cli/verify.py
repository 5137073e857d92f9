"""``casl verify MODEL.json --world NAME [--cell 0.05] [--threads N] [--json]``: where the assist
on the model can keep its promise, and where ``h`` says safe but the chair would touch something.

Prints the certified share of ``{h >= level}``, the false-safe area and where it is, and (with
``--dataset``) the worst margins of the training data; ``--json`` prints the
``casl.verification/v1`` document instead (``docs/verify.md``). See
:mod:`casl.assessment.verification`.
"""

from __future__ import annotations

import argparse
import json
from types import SimpleNamespace

from casl.cli.arguments import positive_count
from casl.core.errors import InvalidConfig, first_error

# casl.VerifyConfig()'s, written out so that `casl verify --help` imports nothing heavy
# (tests/test_cli.py holds them to the library's)
_DEFAULTS = SimpleNamespace(cell=0.05, headings=16)
FINEST_SPLIT = 16  # --min-cell at least cell / 16: four halvings beyond the default's two


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="certify the assist cell by cell and find false-safe floor")
    p.add_argument("model", help="a casl.model/v2 (or v1) JSON file learned for the wheelchair")
    p.add_argument(
        "--world", required=True, help="the bundled world (paper, doorway, ...) or world file"
    )
    p.add_argument(
        "--cell",
        type=float,
        default=_DEFAULTS.cell,
        help=f"cell side [m] (default {_DEFAULTS.cell:g})",
    )
    p.add_argument(
        "--min-cell",
        type=float,
        help=f"smallest cell side after bisection [m], at least cell / {FINEST_SPLIT} "
        "(default cell / 4)",
    )
    p.add_argument(
        "--headings",
        type=positive_count,
        default=_DEFAULTS.headings,
        help=f"heading cells (default {_DEFAULTS.headings})",
    )
    p.add_argument(
        "--threads",
        type=positive_count,
        help="threads deciding the cells (default one per core, at most 4; the result is the same)",
    )
    p.add_argument("--dataset", help="the training dataset, to report its margins too")
    p.add_argument("--json", action="store_true", help="print the casl.verification/v1 JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from casl.assessment.verification import VerifyConfig, verify
    from casl.core.margin_model import load_model, on_floor
    from casl.data.world import World

    try:
        config = VerifyConfig(
            cell=args.cell, min_cell=args.min_cell, headings=args.headings, threads=args.threads
        )
    except ValidationError as exc:
        err = first_error(exc)
        name = "--" + str(err.loc[0]).replace("_", "-") if err.loc else "--min-cell"
        raise InvalidConfig(f"{name}: {err.message}") from None
    finest = config.cell / FINEST_SPLIT
    if config.min_cell is not None and config.min_cell < finest:
        raise InvalidConfig(
            f"--min-cell {config.min_cell:g} m is below cell / {FINEST_SPLIT} ({finest:g} m): "
            "each halving can multiply the undecided cells by eight (x, y and heading), so each "
            "level deeper can cost eight times the one before (cell / 10 already took three "
            "times as long as the default cell / 4)"
        )
    world = World.load(args.world)
    model = on_floor(load_model(args.model), world)  # a margins model: on this world's floor
    dataset = None
    if args.dataset is not None:
        from casl.data.demonstrations import load_dataset

        dataset = load_dataset(args.dataset)
    result = verify(model, world, config, dataset=dataset)
    if args.json:
        print(json.dumps(result.to_json_dict()))
    else:
        print(f"casl verify: {args.model} on world {world.name} ({result.seconds:.1f} s)")
        print(result.describe())
    return 0
