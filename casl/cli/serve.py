"""``casl serve [--host 127.0.0.1] [--port 8080] [--db PATH]``: serve the CASL web app.

The app (``app/``, viser) is imported only when the command runs, so ``import casl`` never pulls in
viser. ``python -m app`` takes the same options (:func:`add_serve_options`).
"""

from __future__ import annotations

import argparse


def add_serve_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1",
                        help="interface to bind (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8080,
                        help="port (default 8080; 0: any free port)")
    parser.add_argument("--db", default=None, metavar="PATH",
                        help="SQLite database (default: $CASL_DB, else casl.db in the user data directory)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="serve the web app: drive, record, rank and watch h refit")
    add_serve_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.server import main  # lazily: viser is the app's dependency, not the library's

    main(host=args.host, port=args.port, db=args.db)
    return 0
