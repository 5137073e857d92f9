"""``python -m app [--host 127.0.0.1] [--port 8080] [--db PATH]``: serve the CASL web app."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from app.cli import add_serve_options
from app.cli import run as serve
from casl.cli import OneLineParser
from casl.core.errors import CaslError


def run(argv: Sequence[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m app", description="Serve the CASL web app.")
    add_serve_options(parser)
    args = parser.parse_args(argv)
    try:
        return serve(args)
    except CaslError as exc:
        print(f"python -m app: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(run())
