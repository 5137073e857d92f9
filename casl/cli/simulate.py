"""``casl simulate WORLD --runs N --seed S -o DATASET.json`` (or ``--world WORLD``, as the
other commands name it): a wheelchair dataset from the scripted drivers
(:func:`casl.simulation.drivers.scripted_dataset`), written as ``casl.dataset/v1``.

The runs are driven by the simulated chair in a bundled world (or a world file), some careful and
some reckless, so the file has successes and failures to fit: ``casl fit DATASET.json -o
MODEL.json``, then ``casl evaluate MODEL.json --world WORLD``, or ``casl import`` it into a
profile to see it in the app.
"""

from __future__ import annotations

import argparse

from casl.cli.arguments import seed, whole
from casl.cli.progress import Progress, add_quiet
from casl.cli.words import counted

MAX_RUNS = 10_000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="drive scripted runs in a world and write them as a dataset"
    )
    p.add_argument(
        "world",
        metavar="WORLD",
        nargs="?",
        help="a bundled world name (paper, doorway, ...) or a world file",
    )
    p.add_argument(
        "--world",
        dest="world_option",
        metavar="WORLD",
        help="the same, as evaluate, suggest and verify name it (give one of the two)",
    )
    p.add_argument(
        "--runs",
        type=whole(1, MAX_RUNS, "about 0.1 s of driving a run: 10,000 take a quarter of an hour"),
        default=12,
        help=f"runs to drive, 1 to {MAX_RUNS:,} (default 12)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the drivers' choices (default 0)")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="DATASET.json",
        help="where to write the casl.dataset/v1 file",
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    from casl.core.files import check_writable
    from casl.data.world import World
    from casl.simulation.drivers import scripted_dataset  # here: `casl simulate --help` stays quick

    world = World.load(_world_name(args))
    check_writable(args.output)  # before driving: a path it cannot write fails now
    with Progress("driving", quiet=args.quiet) as progress:
        dataset = scripted_dataset(world, n_runs=args.runs, seed=args.seed, progress=progress)
    dataset.save(args.output)
    runs = counted(len(dataset.demonstrations), "run")
    successes = counted(len(dataset.successes), "success", "successes")
    print(
        f"{runs} in {world.name!r} ({successes}, {counted(len(dataset.failures), 'failure')}) "
        f"-> {args.output}"
    )
    return 0


def _world_name(args: argparse.Namespace) -> str:
    """The world given as ``WORLD`` or ``--world``: one of them, or both the same."""
    named = {n for n in (args.world, args.world_option) if n is not None}
    if len(named) != 1:
        args.parser.error(
            "give the world once, as WORLD or --world"
            if named
            else "the following arguments are required: WORLD (or --world)"
        )
    return named.pop()
