"""``casl fit DATASET.json -o MODEL.json``: fit h to a dataset file and write the model file.

The settings are :func:`casl.learner.fit_config_for`'s, the same as the app's: options given,
else the dataset's world's recommendation (``--world``, or the bundled world the dataset names),
else the defaults of its dynamics. The first line printed says which were used and why."""

from __future__ import annotations

import argparse
import sys

from casl.cli.options import add_fit_options, fit_overrides, fit_warnings
from casl.errors import InvalidConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="fit a safety model to a dataset file (or a stored profile)")
    p.add_argument("dataset", nargs="?", help="a casl.dataset/v1 JSON file")
    p.add_argument("-o", "--output", help="where to write the casl.model/v2 JSON file")
    p.add_argument("--profile", help="fit the runs stored for this profile and store the model")
    p.add_argument(
        "--db", help="SQLite database (with --profile); default: $CASL_DB or the user data dir"
    )
    p.add_argument(
        "--world",
        help="the world the runs were driven in (a bundled name or a world file): its recommended "
        "settings; with --profile, fit only that world's runs",
    )
    add_fit_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from casl.demonstrations import load_dataset  # here: `casl fit --help` stays quick
    from casl.files import check_writable
    from casl.learner import fit, fit_config_for

    overrides = fit_overrides(args)
    if args.profile is not None:
        from casl.cli.store import fit_profile  # the storage commands own the database side

        return fit_profile(args, overrides)
    if args.dataset is None or args.output is None:
        raise InvalidConfig("give DATASET.json and -o MODEL.json, or --profile NAME")
    check_writable(args.output)  # before the work: a path it cannot write fails now
    dataset = load_dataset(args.dataset)
    chosen = fit_config_for(dataset, args.world, overrides)
    print(f"settings: {chosen.describe()}")
    result = fit(dataset, chosen.config)
    result.model.save(args.output)
    for line in fit_warnings(result, dataset):
        print(line, file=sys.stderr)
    blamed = int(result.credit.blamed.sum())
    print(
        f"{result.status}: {result.n_samples} samples, {result.n_centers} centres, "
        f"{blamed}/{result.credit.h.size} failure samples blamed, "
        f"build {result.build_time * 1e3:.0f} ms, solve {result.solve_time * 1e3:.0f} ms -> {args.output}"
    )
    return 0
