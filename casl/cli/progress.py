"""A progress bar for long commands, on stderr and only on a terminal: a pipe or a file (``casl
evaluate ... 2> log``) and ``--quiet`` get none, so what scripts read stays as it was."""

from __future__ import annotations

import sys
import time
from typing import TextIO

WIDTH = 24  # characters of the bar
INTERVAL = 0.1  # [s] between redraws: a fast loop does not flood the terminal


class Progress:
    """``progress(done, total)`` redraws ``label [#####.....] done/total`` in place; ``close()``
    clears the line. Does nothing unless ``stream`` is a terminal and not ``quiet``."""

    def __init__(self, label: str, *, quiet: bool = False, stream: TextIO | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.on = not quiet and self.stream.isatty()
        self._last = 0.0
        self._drawn = False

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if not self.on or (done < total and now - self._last < INTERVAL):
            return
        self._last = now
        filled = WIDTH * done // max(total, 1)
        bar = "#" * filled + "." * (WIDTH - filled)
        self.stream.write(f"\r{self.label} [{bar}] {done}/{total}")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """Clear the bar's line, so the report that follows starts at the left."""
        if self._drawn:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def add_quiet(parser: object) -> None:
    """``--quiet``: no progress bar even on a terminal."""
    parser.add_argument(  # type: ignore[attr-defined]
        "-q", "--quiet", action="store_true", help="no progress bar on the terminal"
    )
