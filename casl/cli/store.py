"""The storage commands: ``casl profiles list | create NAME [--pin] | delete NAME``,
``casl import FILE --profile NAME``, ``casl runs list | delete RUN_ID --profile NAME``,
``casl runs rate RUN RATING --profile NAME`` (the app's rule, :func:`casl.rating_rewards`),
``casl export --profile NAME -o FILE [--model] [--world W]``, and the
database side of ``casl fit --profile NAME``.

Every command takes ``--db PATH`` (default: ``$CASL_DB``, else ``casl.db`` in the user data
directory, see :func:`casl.storage.default_db_path`). Only ``profiles create`` makes a database
(and its folder); the others refuse a path where there is none, and create nothing.

A profile's PIN comes from ``$CASL_PIN`` if set; else, when stdin is not a terminal, from the
first line of stdin (``printf '%s\n' "$PIN" | casl export ...``); else it is asked on the terminal
(``getpass``, nothing echoed; ``create --pin`` asks twice). Errors are one line on stderr and exit
code 2.
"""

from __future__ import annotations

import argparse
import getpass
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from casl.cli.options import fit_warnings
from casl.cli.words import counted
from casl.core.errors import InvalidConfig, StorageError

if TYPE_CHECKING:
    from casl.storage import ProfileStore, Store

PIN_ENV = "CASL_PIN"


def register(sub: argparse._SubParsersAction) -> None:
    profiles = sub.add_parser("profiles", help="list, create or delete the profiles of a database")
    actions = profiles.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = actions.add_parser("list", help="list the profiles with their runs and models")
    _add_db(p)
    p.set_defaults(func=run_list)
    p = actions.add_parser("create", help="create a profile")
    p.add_argument("name", metavar="NAME")
    p.add_argument(
        "--pin",
        action="store_true",
        help=f"protect it with a PIN (${PIN_ENV}, else a line on stdin, else asked)",
    )
    _add_db(p)
    p.set_defaults(func=run_create)
    p = actions.add_parser("delete", help="delete a profile and all its runs and models")
    p.add_argument("name", metavar="NAME")
    p.add_argument(
        "--yes", action="store_true", help="do not ask (needed when stdin is not a terminal)"
    )
    _add_db(p)
    p.set_defaults(func=run_delete)

    p = sub.add_parser(
        "import", help="import a casl.dataset/v1 file into a profile (all or nothing)"
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("--profile", required=True, metavar="NAME")
    _add_db(p)
    p.set_defaults(func=run_import)

    runs = sub.add_parser("runs", help="list or delete single runs of a profile")
    run_actions = runs.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = run_actions.add_parser(
        "list", help="list the runs of a profile (id, world, outcome, rating)"
    )
    p.add_argument("--profile", required=True, metavar="NAME")
    p.add_argument("--world", help="only the runs of this world")
    _add_db(p)
    p.set_defaults(func=run_runs_list)
    p = run_actions.add_parser(
        "delete", help="delete one run (recorded in the ranking history; refit afterwards)"
    )
    p.add_argument("run_id", type=int, metavar="RUN_ID", help="the id shown by `casl runs list`")
    p.add_argument("--profile", required=True, metavar="NAME")
    _add_db(p)
    p.set_defaults(func=run_runs_delete)
    p = run_actions.add_parser(
        "rate",
        help="rate one successful or stopped run 1..5 as the app does "
        "(1 far too close, 2 too close, 3 all right, 4 comfortable, 5 relaxed)",
    )
    p.add_argument("run_id", type=int, metavar="RUN", help="the id shown by `casl runs list`")
    # casl.data.rewards.RATINGS, not imported here: building the parser loads no numpy
    p.add_argument("rating", type=int, choices=(1, 2, 3, 4, 5), metavar="RATING", help="1..5")
    p.add_argument("--profile", required=True, metavar="NAME")
    _add_db(p)
    p.set_defaults(func=run_runs_rate)

    p = sub.add_parser("export", help="export a profile's runs (casl.dataset/v1) or latest model")
    p.add_argument("--profile", required=True, metavar="NAME")
    p.add_argument("-o", "--output", required=True, metavar="FILE")
    p.add_argument("--model", action="store_true", help="export the latest model (casl.model/v2)")
    p.add_argument(
        "--world", help="only the runs (or, with --model, the latest model) of this world"
    )
    _add_db(p)
    p.set_defaults(func=run_export)


def _add_db(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db",
        metavar="PATH",
        help="SQLite database (default: $CASL_DB, else casl.db in the user data directory, "
        "~/.local/share/casl/)",
    )


def _db_path(args: argparse.Namespace) -> Path:
    from casl.storage import default_db_path  # here: the storage commands' --help stays quick

    return Path(args.db).expanduser() if args.db else default_db_path()


def _store(args: argparse.Namespace, *, create: bool = False, read: bool = False) -> Store:
    """The database of ``--db``; unless ``create``, one that exists already (nothing is made).
    ``read``: the command only reads, so a file it cannot write (read-only media, no permission)
    is opened read-only instead of refused."""
    from casl.storage import Store

    path = _db_path(args)
    if not create:
        if not path.parent.is_dir():
            raise StorageError(
                f"no database at {str(path)!r}: the folder {str(path.parent)!r} does not exist"
            )
        if not path.is_file():
            raise StorageError(
                f"no database at {str(path)!r}; `casl profiles create NAME` makes one"
            )
    if path.is_file() and not (os.access(path, os.W_OK) and os.access(path.parent, os.W_OK)):
        if read:
            return Store(path, read_only=True)
        raise StorageError(
            f"cannot change {str(path)!r}: it is read-only (read-only media or no permission); "
            "`casl profiles list`, `casl runs list` and `casl export` can still read it"
        )
    return Store(path)


def _ask_pin(prompt: str, *, confirm: bool = False) -> str:
    """The PIN from ``$CASL_PIN``, else a line of stdin when it is not a terminal, else typed."""
    if os.environ.get(PIN_ENV):
        return os.environ[PIN_ENV]
    if not sys.stdin.isatty():
        pin = sys.stdin.readline().rstrip("\r\n")
        if not pin:
            raise StorageError(
                f"a PIN is needed: give it as a line on stdin, set {PIN_ENV}, or run in a terminal"
            )
        return pin
    pin = getpass.getpass(prompt)
    if confirm and getpass.getpass("again: ") != pin:
        raise InvalidConfig("the two PINs differ; nothing was created")
    return pin


def _open(store: Store, name: str) -> ProfileStore:
    pin = _ask_pin(f"PIN of {name}: ") if store.profile_info(name).has_pin else None
    return store.open_profile(name, pin)


def run_list(args: argparse.Namespace) -> int:
    path = _db_path(args)
    chosen = bool(args.db or os.environ.get("CASL_DB"))  # a typed path with no folder is refused
    if not path.exists() and (path.parent.is_dir() or not chosen):  # say so, making nothing
        print(
            f"no profiles in {path} (no database yet); create one with `casl profiles create NAME`"
        )
        return 0
    with _store(args, read=True) as store:
        profiles = store.list_profiles()
        if not profiles:
            print(f"no profiles in {store.path}; create one with `casl profiles create NAME`")
            return 0
        width = max(len(p.name) for p in profiles)
        print(f"{'NAME':<{width}}  RUNS  MODELS  PIN  CREATED")
        for p in profiles:
            pin = "yes" if p.has_pin else "no"
            locked = "  (locked)" if p.locked_until is not None else ""
            print(
                f"{p.name:<{width}}  {p.n_runs:>4}  {p.n_models:>6}  {pin:<3}  {p.created[:19]}{locked}"
            )
    return 0


def run_create(args: argparse.Namespace) -> int:
    pin = None
    if args.pin:
        pin = _ask_pin(f"new PIN for {args.name}: ", confirm=True)
    with _store(args, create=True) as store:
        info = store.create_profile(args.name, pin=pin)
        print(
            f"created profile {info.name!r}{' with a PIN' if info.has_pin else ''} in {store.path}"
        )
    return 0


def run_delete(args: argparse.Namespace) -> int:
    with _store(args) as store:
        info = store.profile_info(args.name)
        _confirm_delete(info.name, info.n_runs, info.n_models, yes=args.yes)
        pin = _ask_pin(f"PIN of {info.name}: ") if info.has_pin else None
        store.delete_profile(info.name, pin)
        print(
            f"deleted profile {info.name!r} with {counted(info.n_runs, 'run')} and "
            f"{counted(info.n_models, 'model')}"
        )
    return 0


def _confirm_delete(name: str, n_runs: int, n_models: int, *, yes: bool) -> None:
    """Deleting a profile cannot be undone: ``--yes``, or a ``y`` typed on the terminal."""
    what = f"profile {name!r} with its {counted(n_runs, 'run')} and {counted(n_models, 'model')}"
    if yes:
        return
    if not sys.stdin.isatty():
        raise InvalidConfig(f"deleting {what} cannot be undone: give --yes to delete it")
    answer = input(f"delete {what}? This cannot be undone [y/N] ")
    if answer.strip().lower() not in ("y", "yes"):
        raise InvalidConfig(f"kept {what}")


def run_import(args: argparse.Namespace) -> int:
    from casl.data.demonstrations import load_dataset

    dataset = load_dataset(args.file)  # a bad file fails here, before the database is opened
    with _store(args) as store:
        profile = _open(store, args.profile)
        runs = profile.import_dataset(dataset, source=os.path.basename(args.file))
        print(
            f"imported {counted(len(runs), 'run')} from {args.file} into profile {profile.name!r}"
        )
    return 0


def run_runs_list(args: argparse.Namespace) -> int:
    with _store(args, read=True) as store:
        profile = _open(store, args.profile)
        runs = profile.runs(args.world)
        if not runs:
            print(f"profile {profile.name!r} has no runs{_in_world(args.world)}")
            return 0
        numbers = _app_numbers(profile)
        print(
            f"{'ID':>5}  {'WORLD':<12}  {'OUTCOME':<10}  {'SAMPLES':>7}  RATING  NAME  IN THE APP"
        )
        for r in runs:
            rating = "-" if r.rating is None else str(r.rating)
            print(
                f"{r.id:>5}  {r.world or '-':<12}  {r.outcome or '-':<10}  {r.n_samples:>7}  "
                f"{rating:>6}  {r.name}  Run {numbers[r.id]}"
            )
    return 0


def _app_numbers(profile: ProfileStore) -> dict[int, int]:
    """Each run's number in the app ("Run 1" is the first run of its world)."""
    seen: dict[str | None, int] = {}
    out = {}
    for r in profile.runs():
        seen[r.world] = seen.get(r.world, 0) + 1
        out[r.id] = seen[r.world]
    return out


def run_runs_rate(args: argparse.Namespace) -> int:
    from casl.data.rewards import RATING_WORDS

    with _store(args) as store:
        profile = _open(store, args.profile)
        profile.rate(args.run_id, args.rating)
        run = profile.run(args.run_id)
        demo = next(d for d in profile.dataset(run.world).demonstrations if d.id == run.name)
        too_close = " (too close for you)" if demo.label == "semisafe" else ""
        print(
            f"rated run {run.id} (Run {_app_numbers(profile)[run.id]}{_in_world(run.world)}) "
            f"{args.rating}, {RATING_WORDS[args.rating]}: reward {demo.reward:.2f}, "
            f"{demo.label}{too_close}"
        )
    return 0


def run_runs_delete(args: argparse.Namespace) -> int:
    with _store(args) as store:
        profile = _open(store, args.profile)
        run = profile.delete_run(args.run_id)
        print(
            f"deleted run {run.id} ({run.name!r}, {run.outcome or 'no outcome'}"
            f"{_in_world(run.world)}) of profile {profile.name!r}"
        )
    return 0


def _in_world(world: str | None) -> str:
    return f" in world {world!r}" if world else ""


def _check_world(profile: ProfileStore, world: str) -> None:
    """``--world`` must name a world this profile has runs in (else one line and exit 2)."""
    have = sorted({r.world or "(none)" for r in profile.runs()})
    if world not in have:
        listing = ", ".join(have) if have else "none: the profile has no runs"
        raise InvalidConfig(
            f"profile {profile.name!r} has no runs in world {world!r}; worlds with runs: {listing}"
        )


def run_export(args: argparse.Namespace) -> int:
    from casl.core.files import check_writable

    check_writable(args.output)
    with _store(args, read=True) as store:
        profile = _open(store, args.profile)
        if args.world is not None and not args.model:
            _check_world(profile, args.world)
        if args.model:
            model = profile.export_model(args.output, world=args.world)
            print(
                f"wrote the latest model of {profile.name!r} ({model.centers.shape[0]} centres) "
                f"to {args.output}"
            )
            return 0
        dataset = profile.export_dataset(args.output, world=args.world)
        print(
            f"wrote {counted(len(dataset.demonstrations), 'run')} of {profile.name!r} to {args.output}"
        )
    return 0


def _world_option(given: str | None) -> tuple[str | None, Any]:
    """``--world`` of ``fit --profile``: the name its runs are stored under, and what
    :func:`fit_config_for` takes. A world file is loaded, so its runs are found by the world's
    name (a dataset naming a world nobody bundled is fitted with ``--world FILE``)."""
    if given is None or not Path(given).is_file():
        return given, given
    from casl.data.world import World

    loaded = World.load(given)
    return loaded.name, loaded


def fit_profile(args: argparse.Namespace, overrides: dict[str, Any]) -> int:
    """``casl fit --profile NAME [--world W] [--db PATH] [-o MODEL.json]``: fit the profile's
    stored runs (rewards from its ranking) with the app's settings (:func:`fit_config_for`),
    store the model, and print what was used and one line of results."""
    from casl.core.files import check_writable
    from casl.learner import fit, fit_config_for

    if getattr(args, "dataset", None) is not None:
        raise InvalidConfig("give a DATASET file or --profile NAME, not both")
    if getattr(args, "output", None):
        check_writable(args.output)
    with _store(args) as store:
        profile = _open(store, args.profile)
        world, settings_of = _world_option(getattr(args, "world", None))
        dataset, run_ids = profile.dataset_with_run_ids(world)
        chosen = fit_config_for(dataset, settings_of, overrides)
        print(f"settings: {chosen.describe()}")
        result = fit(dataset, chosen.config)  # storage stores; the command fits
        stored = profile.save_model(result, run_ids=run_ids, world=world)
        if getattr(args, "output", None):
            result.model.save(args.output)
        for line in fit_warnings(result, dataset):
            print(line, file=sys.stderr)
        blamed = int(result.credit.blamed.sum())
        target = f" -> {args.output}" if getattr(args, "output", None) else ""
        print(
            f"{result.status}: {result.n_samples} samples of {counted(len(stored.run_ids), 'run')}, "
            f"{result.n_centers} centres, {blamed}/{result.credit.h.size} failure samples blamed, "
            f"build {result.build_time * 1e3:.0f} ms, solve {result.solve_time * 1e3:.0f} ms; "
            f"stored as model {stored.id} of profile {profile.name!r}{target}"
        )
    return 0
