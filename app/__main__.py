"""``python -m app [--host 127.0.0.1] [--port 8080] [--db PATH]``: serve the CASL web app."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from casl.cli.serve import add_serve_options


def run(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app", description="Serve the CASL web app.")
    add_serve_options(parser)
    args = parser.parse_args(argv)
    from app.server import main

    main(host=args.host, port=args.port, db=args.db)
    return 0


if __name__ == "__main__":
    raise SystemExit(run())
