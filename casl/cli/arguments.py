"""``argparse`` types for the integers the commands take, so a bad value is a usage error
(exit code 2, the usage and one ``error:`` line) before any work starts or any file is made."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None


def seed(text: str) -> int:
    """A random seed: a whole number >= 0 (numpy's generators refuse negative seeds)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {value}")
    return value


def count(text: str) -> int:
    """How many of something: a whole number >= 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {value}")
    return value


def positive_count(text: str) -> int:
    """How many of something, at least one."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {value}")
    return value


def whole(low: int, high: int, why: str) -> Callable[[str], int]:
    """An ``argparse`` type: a whole number from ``low`` to ``high``; a value outside is refused
    with the bound and ``why`` (what the program can hold, or would take)."""

    def parse(text: str) -> int:
        value = _integer(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"must be a whole number from {low} to {high:,} ({why}), got {value}"
            )
        return value

    return parse


def number(low: float, high: float, why: str, *, above: bool = False) -> Callable[[str], float]:
    """An ``argparse`` type: a finite number in ``[low, high]`` (``(low, high]`` if ``above``);
    a value outside is refused with the bound and ``why``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        inside = (value > low if above else value >= low) and value <= high
        if not (math.isfinite(value) and inside):
            opening = ">" if above else ">="
            raise argparse.ArgumentTypeError(
                f"must be a number {opening} {low:g} and <= {high:g} ({why}), got {text}"
            )
        return value

    return parse


__all__ = ["count", "number", "positive_count", "seed", "whole"]
