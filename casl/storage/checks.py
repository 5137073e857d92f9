"""Checks of the values a caller hands the store, each raising
:class:`casl.core.errors.InvalidConfig` with a message that says what was expected. (The exports'
atomic write is :mod:`casl.core.files`.)"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from casl.core.errors import InvalidConfig
from casl.core.files import write_atomically

__all__ = ["finite_or_none", "int64", "printable", "short", "to_json", "token", "write_atomically"]

INT64_MAX = 2**63 - 1
_TOKEN = re.compile(r"[A-Za-z0-9_.-]{1,64}")  # worlds and outcomes


def short(value: object, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters: hostile input never floods a message."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def token(value: object, what: str) -> str:
    """1 to 64 of ``A-Z a-z 0-9 _ . -`` (a world's name)."""
    if not isinstance(value, str) or not _TOKEN.fullmatch(value):
        raise InvalidConfig(f"{what} must be 1 to 64 of A-Z a-z 0-9 _ . -, got {short(value)}")
    return value


def printable(value: object, what: str) -> str:
    """1 to 64 printable characters (an outcome)."""
    if not isinstance(value, str) or not 1 <= len(value) <= 64 or not value.isprintable():
        raise InvalidConfig(f"{what} must be 1 to 64 printable characters, got {short(value)}")
    return value


def to_json(value: Any, what: str) -> str:
    """``value`` as JSON text with sorted keys; NaN and infinity refused."""
    try:
        return json.dumps(value, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise InvalidConfig(f"{what} must be JSON data with finite numbers: {exc}") from exc


def finite_or_none(value: object, what: str) -> float | None:
    """A finite float, or None for None; booleans are not numbers here."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InvalidConfig(f"{what} must be a number, got {type(value).__name__}")
    if not math.isfinite(float(value)):
        raise InvalidConfig(f"{what} must be finite, got {value}")
    return float(value)


def int64(value: object, what: str) -> int:
    """An integer SQLite can hold (ids, ranks, ratings)."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or abs(int(value)) > INT64_MAX
    ):
        raise InvalidConfig(f"{what} must be an integer of at most 64 bits, got {short(value)}")
    return int(value)
