"""``casl dataset from-csv FILE -o DATASET.json``: recorded runs, one CSV row per sample, written
as ``casl.dataset/v1`` (the rules: :mod:`casl.data.importers`).

What the import decided (label aliases read, rewards or controls filled in, how the rows were
split into runs) is printed, one line each, and kept in the dataset's ``imported`` field.
"""

from __future__ import annotations

import argparse

from casl.cli.arguments import number


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="bring recorded runs in as a casl dataset")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    csv = actions.add_parser(
        "from-csv",
        help="a CSV file of one row per sample (run, t, state columns, label, reward, controls)",
        description="Columns run, t, label, reward by name; controls u_*, ux beside x, or the "
        "dynamics' control names; every other column a state coordinate. Without a run column "
        "runs split where the label changes, t steps back or jumps, or (without t) the state "
        "jumps. Labels unsafe and daring are read as failure and semisafe.",
    )
    csv.add_argument("file", metavar="FILE", help="the CSV file, with a header row")
    csv.add_argument(
        "-o", "--output", required=True, metavar="DATASET.json", help="where to write it"
    )
    csv.add_argument(
        "--dt",
        type=number(0.0, 3600.0, "a sample period in seconds", above=True),
        help="sample period [s] (needed without a t column)",
    )
    csv.add_argument(
        "--dynamics",
        default="single_integrator",
        help="the robot's dynamics (default single_integrator, of as many axes as state columns)",
    )
    csv.add_argument(
        "--gap",
        type=number(1.0, 1e6, "a multiple of the median step", above=True),
        default=3.0,
        help="without a run column: a step this many times the median one starts a run (3)",
    )
    csv.add_argument("--states", metavar="COL,COL", help="the state columns, in order")
    csv.add_argument("--controls", metavar="COL,COL", help="the control columns, in order")
    csv.set_defaults(func=run, parser=csv)


def run(args: argparse.Namespace) -> int:
    from casl.core.files import check_writable
    from casl.data.importers import from_csv

    check_writable(args.output)  # before reading: a path it cannot write fails now
    imported = from_csv(
        args.file,
        dt=args.dt,
        dynamics=args.dynamics,
        gap=args.gap,
        states=_columns(args.states),
        controls=_columns(args.controls),
    )
    dataset = imported.dataset
    for note in imported.notes:
        print(f"note: {note}")
    dataset.save(args.output)
    labels = [d.label for d in dataset.demonstrations]
    counts = ", ".join(f"{labels.count(k)} {k}" for k in ("safe", "semisafe", "failure"))
    dim = dataset.dynamics_model().state_dim
    print(f"{len(labels)} runs ({counts}), {dim}-D {dataset.dynamics} -> {args.output}")
    return 0


def _columns(text: str | None) -> list[str] | None:
    return [c.strip() for c in text.split(",") if c.strip()] if text else None
