"""``casl serve [--host 127.0.0.1] [--port 8080] [--db PATH]``: serve the CASL web app.

The library's command line (:mod:`casl.cli`) knows nothing of the app: it loads the extra
sub-commands registered under the ``casl.commands`` entry-point group, and this module is the
app's entry there (see ``pyproject.toml``), so the dependency runs one way, ``app`` -> ``casl``.
Building the parser imports neither viser nor the server; :func:`run` does. ``python -m app``
takes the same options (:func:`add_serve_options`).

Bad options are refused before viser starts, with one line and exit code 2: a port outside
0..65535, a host that does not resolve or is not an address of this machine, a port already in
use (viser would silently move to the next free one).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.binding import check_bindable


def port_number(text: str) -> int:
    """An ``argparse`` type: a TCP port, 0..65535 (0: any free port)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0..65535 (0: any free port), got {port}")
    return port


def add_serve_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1: this machine only)",
    )
    parser.add_argument(
        "--port", type=port_number, default=8080, help="port (default 8080; 0: any free port)"
    )
    parser.add_argument(
        "--db",
        default=None,
        metavar="PATH",
        help="SQLite database (default: $CASL_DB, else casl.db in the user data directory)",
    )


def announce_new_database(db: str | None) -> None:
    """Say so on start when the database does not exist yet, so a mistyped ``--db`` is seen at
    once: the server makes a new, empty one there (and its folders)."""
    from casl.storage import default_db_path

    path = Path(db).expanduser() if db else default_db_path()
    if path.exists():
        return
    missing = path.parent
    while not missing.parent.exists() and missing != missing.parent:
        missing = missing.parent
    folder = f" and the folder {str(missing)!r}" if not path.parent.exists() else ""
    print(
        f"casl serve: no database at {str(path)!r} yet: making a new, empty one{folder}",
        file=sys.stderr,
        flush=True,
    )


def register(sub: argparse._SubParsersAction) -> None:
    """The ``casl.commands`` entry point: add ``serve`` to the ``casl`` command line."""
    p = sub.add_parser("serve", help="serve the web app: drive, record, rank and watch h refit")
    add_serve_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_bindable(args.host, args.port)
    announce_new_database(args.db)
    from app.server import main  # here, not at import: building the parser stays quick

    main(host=args.host, port=args.port, db=args.db)
    return 0


__all__ = ["add_serve_options", "check_bindable", "port_number", "register", "run"]
