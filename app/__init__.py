"""The CASL web app (viser): drive the wheelchair, record and rank runs, watch h refit live.

``python -m app`` or ``casl serve`` starts it; :func:`main` is the entry point. The app turns user
actions into :mod:`casl` library calls and library results into scene and GUI updates; it holds no
learning maths (see ``docs/app.md``). ``CaslApp`` and ``main`` are imported on first use, so
``casl``'s command line can load :mod:`app.cli` (the ``serve`` command) without viser.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.server import CaslApp, main


def __getattr__(name: str) -> Any:
    if name in ("CaslApp", "main"):
        from app import server

        return getattr(server, name)
    raise AttributeError(f"module 'app' has no attribute {name!r}")


__all__ = ["CaslApp", "main"]
