"""Assessment: evaluation, metrics, shared control and the verification of the assist."""

from __future__ import annotations

import importlib
from types import ModuleType


def __getattr__(name: str) -> ModuleType:
    """A module of this layer read as an attribute (``casl.core.kernel``) loads on first use."""
    if name.startswith("__"):
        raise AttributeError(name)
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as error:
        if error.name != f"{__name__}.{name}":
            raise  # the module is there and something it imports is not
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from error
