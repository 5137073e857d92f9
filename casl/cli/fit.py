"""``casl fit DATASET.json -o MODEL.json``: fit h to a dataset file and write the model file."""

from __future__ import annotations

import argparse

from casl.cli.options import add_fit_options, fit_config_from
from casl.demonstrations import load_dataset
from casl.errors import InvalidConfig
from casl.learner import fit


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="fit a safety model to a dataset file (or a stored profile)")
    p.add_argument("dataset", nargs="?", help="a casl.dataset/v1 JSON file")
    p.add_argument("-o", "--output", help="where to write the casl.model/v1 JSON file")
    p.add_argument("--profile", help="fit the runs stored for this profile and store the model")
    p.add_argument(
        "--db", help="SQLite database (with --profile); default: $CASL_DB or the user data dir"
    )
    add_fit_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    config = fit_config_from(args)
    if args.profile is not None:
        from casl.cli.store import fit_profile  # the storage commands own the database side

        return fit_profile(args, config)
    if args.dataset is None or args.output is None:
        raise InvalidConfig("give DATASET.json and -o MODEL.json, or --profile NAME")
    dataset = load_dataset(args.dataset)
    result = fit(dataset, config)
    result.model.save(args.output)
    blamed = int(result.credit.blamed.sum())
    print(
        f"{result.status}: {result.n_samples} samples, {result.n_centers} centres, "
        f"{blamed}/{result.credit.h.size} failure samples blamed, "
        f"build {result.build_time * 1e3:.0f} ms, solve {result.solve_time * 1e3:.0f} ms -> {args.output}"
    )
    return 0
