"""``casl fit DATASET.json [MORE.json ...] -o MODEL.json``: fit h to dataset files and write the
model file.

The settings are :func:`casl.learner.fit_config_for`'s, the same as the app's: options given,
else the dataset's world's recommendation (``--world``, or the bundled world the dataset names),
else the defaults of its dynamics. The first line printed says which were used and why.

Several files (say, one per world a person drove) are fitted as one profile: with ``--space
margins`` (``h`` over the clearance at the chair's rim, :mod:`casl.learner.margins`), each run is
read in its own world, and the model (``casl.model/v3``) carries to any world."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from casl.cli.options import add_fit_options, fit_overrides, fit_warnings
from casl.core.errors import InvalidConfig

if TYPE_CHECKING:
    from casl.data.demonstrations import Dataset
    from casl.data.world import World
    from casl.learner import FitResult


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit", help="fit a safety model to dataset files (or a stored profile)")
    p.add_argument(
        "dataset",
        nargs="*",
        help="casl.dataset/v1 JSON files (several: one profile's runs in several worlds)",
    )
    p.add_argument(
        "-o", "--output", help="where to write the model JSON file (casl.model/v2, or v3)"
    )
    p.add_argument("--profile", help="fit the runs stored for this profile and store the model")
    p.add_argument(
        "--db", help="SQLite database (with --profile); default: $CASL_DB or the user data dir"
    )
    p.add_argument(
        "--world",
        help="the world the runs were driven in (a bundled name or a world file): its recommended "
        "settings, and the world of runs that name none; with --profile, fit only that world's runs",
    )
    add_fit_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from casl.core.files import check_writable
    from casl.data.demonstrations import load_dataset  # here: `casl fit --help` stays quick
    from casl.learner import fit, fit_config_for
    from casl.learner.config import run_worlds
    from casl.learner.margins import combine

    overrides = fit_overrides(args)
    if args.profile is not None:
        from casl.cli.store import fit_profile  # the storage commands own the database side

        if args.dataset:
            raise InvalidConfig("give DATASET.json files or --profile NAME, not both")
        args.dataset = None  # fit_profile's own check reads None as "no file"
        return fit_profile(args, overrides)
    if not args.dataset or args.output is None:
        raise InvalidConfig("give DATASET.json and -o MODEL.json, or --profile NAME")
    check_writable(args.output)  # before the work: a path it cannot write fails now
    world = _world(args.world)
    datasets = [_with_world(load_dataset(path), world) for path in args.dataset]
    for path, each in zip(args.dataset, datasets, strict=True):
        for note in each.notes():  # what the files said another way (label aliases, ...)
            print(f"note: {path}: {note}", file=sys.stderr)
    dataset = combine(datasets)
    chosen = fit_config_for(dataset, world if len(datasets) == 1 else None, overrides)
    if len(run_worlds(dataset)) > 1 and chosen.config.space != "margins":
        raise InvalidConfig(
            "several dataset files of different worlds make one profile across worlds, which "
            "only a margins fit can learn (h over the clearance): drop --space floor, or fit "
            "one file"
        )
    print(f"settings: {chosen.describe()}")
    result = fit(dataset, chosen.config, worlds=[world] if world is not None else None)
    result.model.save(args.output)
    for line in fit_warnings(result, dataset):
        print(line, file=sys.stderr)
    print(_summary(result, args.output))
    missed = result.contacts_missed
    if missed:
        print(
            f"warning: {len(missed)} failed run(s) still end at h >= 0 at their contact: "
            + ", ".join(missed),
            file=sys.stderr,
        )
    return 0


def _world(name: str | None) -> World | None:
    """``--world``: a bundled name or a world file, refused in :func:`fit_config_for`'s words."""
    from casl.core.errors import InvalidWorld
    from casl.data.world import World

    if name is None:
        return None
    try:
        return World.load(name)
    except InvalidWorld as exc:
        raise InvalidConfig(f"world {name!r}: {exc}") from None


def _with_world(dataset: Dataset, world: World | None) -> Dataset:
    """The dataset, its runs that name no world set to ``--world``'s."""
    from casl.learner.margins import run_world

    if world is None or all(run_world(d, dataset) for d in dataset.demonstrations):
        return dataset
    return dataset.model_copy(update={"world": world.name})  # type: ignore[call-arg]


def _summary(result: FitResult, output: str) -> str:
    blamed = int(result.credit.blamed.sum())
    line = (
        f"{result.status}: {result.n_samples} samples, {result.n_centers} centres, "
        f"{blamed}/{result.credit.h.size} failure samples blamed, "
        f"build {result.build_time * 1e3:.0f} ms, solve {result.solve_time * 1e3:.0f} ms -> {output}"
    )
    from casl.core.margin_model import MarginModel

    model = result.model
    if isinstance(model, MarginModel):
        margin = model.clearance_at(0.0)
        said = "none found" if margin is None else f"{margin:.2f} m"
        line += f"\nmargin (h = 0 at a clearance of): {said}; {model.describe_origin()}"
    return line
