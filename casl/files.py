"""Reading and writing the JSON files of every casl format, with the same guarantees everywhere:
a file that cannot be read or is not JSON raises the format's own error with the path and the
reason, and a write goes through a temporary file and a rename, so a crash never leaves half a
file where a good one was."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from casl.errors import InvalidFile


def read_json(
    path: str | Path | Traversable, *, kind: str, error: type[InvalidFile] = InvalidFile
) -> Any:
    """The parsed JSON document at ``path`` (a file, or package data from
    :mod:`importlib.resources`); ``kind`` names it in messages ("dataset", ...)."""
    try:
        source = Path(path) if isinstance(path, str) else path
        text = source.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise error(f"cannot read {kind} {str(path)!r}: {reason}") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{str(path)!r} is not JSON: {exc.msg} at line {exc.lineno}") from exc


def write_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, an fsync and a rename.

    An :class:`OSError` names ``path``, not the temporary file (a missing folder, a folder in the
    way, no permission)."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(
            errno.EISDIR, f"cannot write {str(path)!r}: it is a folder; give a file name"
        )
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        if not path.parent.is_dir():
            reason = f"its folder {str(path.parent)!r} does not exist"
        raise type(exc)(exc.errno, f"cannot write {str(path)!r}: {reason}") from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_json(path: str | Path, document: Any, *, indent: int | None = None) -> None:
    """:func:`write_atomically` of ``document`` as JSON (NaN and infinity refused)."""
    write_atomically(path, json.dumps(document, indent=indent, allow_nan=False))
