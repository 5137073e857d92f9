"""Text that goes into viser's markdown: escaped, because viser renders markdown and HTML raw."""

from __future__ import annotations

import html
import re

_MARKDOWN = re.compile(r"([\\`*_{}\[\]()#+\-.!|~])")


def md(text: object) -> str:
    """``text`` safe inside markdown: HTML-escaped, markdown punctuation backslash-escaped, and
    newlines turned into spaces (so no one can start a heading or a table row)."""
    escaped = _MARKDOWN.sub(r"\\\1", str(text))  # first: the entities below must stay whole
    return html.escape(escaped, quote=True).replace("\r", " ").replace("\n", " ")


__all__ = ["md"]
