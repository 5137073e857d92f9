"""The CASL web app (viser): drive the wheelchair, record and rank runs, watch h refit live.

``python -m app`` or ``casl serve`` starts it; :func:`main` is the entry point. The app turns user
actions into :mod:`casl` library calls and library results into scene and GUI updates; it holds no
learning maths (see ``docs/app.md``).
"""

from app.server import CaslApp, main

__all__ = ["CaslApp", "main"]
