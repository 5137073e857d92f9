"""The ``casl`` command line.

Each sub-command lives in its own module of this package that defines ``register(subparsers)``;
the module adds its parser and sets ``func`` to a callable taking the parsed arguments and
returning an exit code. Library errors (:class:`casl.CaslError`) and bad files become one line on
stderr and exit code 2; no traceback reaches the user.

Other packages add sub-commands through the ``casl.commands`` entry-point group, whose entries
are such ``register`` functions: the web app's ``casl serve`` is one (``app.cli:register``), so
the library never imports the app.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from casl.core.errors import CaslError

COMMAND_MODULES = (
    "fit",
    "paper",
    "evaluate",
    "simulate",
    "store",
    "suggest",
    "verify",
    "dataset",
)
ENTRY_POINT_GROUP = "casl.commands"


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line on stderr too (argparse would print the usage first), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every sub-command. Their modules import nothing heavy at the top (each
    ``run`` imports the library it needs), so ``--help`` and a usage error answer at once; the
    ``casl.commands`` entry points are looked up (tens of ms) only when ``argv`` names no
    built-in command."""
    parser = OneLineParser(prog="casl", description="Credit Assignment Safety Learning")
    parser.add_argument("--version", action=_Version, nargs=0, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"casl.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"casl.cli.{name}":
                raise
            continue  # a command not built yet
        module.register(sub)
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    if words and words[0] in sub.choices:
        return parser
    from importlib.metadata import entry_points

    for entry in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        entry.load()(sub)
    return parser


class _Version(argparse.Action):
    """``--version``, read only when asked (the package's metadata, not an import of casl)."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            number = version("casl")
        except PackageNotFoundError:
            from casl import __version__ as number
        parser.exit(0, f"casl {number}\n")


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _run(argv)
    except BrokenPipeError:  # the reader stopped early (`casl ... | head`): stop quietly
        _silence_stdout()
        return 141  # as a command the pipe's SIGPIPE ended (128 + 13)
    except KeyboardInterrupt:  # Ctrl-C anywhere, the imports and the parsing included
        print(f"casl: interrupted{_command_of(argv)}", file=sys.stderr)
        return 130  # as a command SIGINT ended (128 + 2)


def _command_of(argv: Sequence[str] | None) -> str:
    """`` (fit)``: the sub-command the user typed, for the interrupted line."""
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    return f" ({words[0]})" if words else ""


def _silence_stdout() -> None:
    """Point stdout at the null device: the interpreter flushes it once more at exit, which on a
    closed pipe would fail again (Python's documented way to end on EPIPE)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        raise
    except CaslError as exc:
        print(f"casl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(
            f"casl {args.command}: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    sys.exit(main())
