"""Counts in the commands' sentences: ``1 run``, ``2 runs``, ``1 success``, ``2 successes``."""

from __future__ import annotations


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and ``noun``, in the plural (``plural``, else ``noun + "s"``) unless ``n`` is 1."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


__all__ = ["counted"]
