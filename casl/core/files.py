"""Reading and writing the JSON files of every casl format, with the same guarantees everywhere:
a file that cannot be read or is not JSON raises the format's own error with the path and the
reason, and a write goes through a temporary file and a rename, so a crash never leaves half a
file where a good one was (a symlink's target is written, a device or FIFO written into; a folder
is refused). :func:`check_writable` refuses an output path before the work that fills it."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from casl.core.errors import InvalidFile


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


def output_target(path: str | Path) -> Path:
    """Where writing to ``path`` lands: a symlink's target (followed to the end), else ``path``.

    Raises :class:`IsADirectoryError` for a folder, naming ``path``."""
    given = Path(path)
    target = Path(os.path.realpath(given)) if given.is_symlink() else given
    if target.is_dir():
        raise IsADirectoryError(
            errno.EISDIR, f"cannot write {str(given)!r}: it is a folder; give a file name"
        )
    return target


def check_writable(path: str | Path) -> None:
    """Refuse, before any work, an output path that cannot be written: a folder, a missing
    folder, or a place where no file can be made (read-only media, no permission). Special files
    (``/dev/null``, a FIFO) must be open for writing; a regular file's folder must take a new
    file, which is what :func:`write_atomically` will need. Raises an :class:`OSError` naming
    ``path`` (never a temporary file)."""
    given = Path(path)
    target = output_target(given)
    if target.exists() and not target.is_file():
        if not os.access(target, os.W_OK):
            raise PermissionError(errno.EACCES, f"cannot write {str(given)!r}: permission denied")
        return
    try:
        probe = _temporary_beside(target)
        with open(probe, "x", encoding="utf-8"):
            pass
        probe.unlink()
    except OSError as exc:
        raise _naming(exc, given, target) from None


def check_folder_writable(folder: str | Path) -> None:
    """Refuse, before any work, a folder that files cannot be written into, or made in: a file
    in the way, or read-only media (the nearest folder that exists must take a new file)."""
    given = Path(folder)
    existing = given
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise NotADirectoryError(
            errno.ENOTDIR, f"cannot write into {str(given)!r}: {str(existing)!r} is a file"
        )
    try:
        probe = _temporary_beside(existing / "probe")
        with open(probe, "x", encoding="utf-8"):
            pass
        probe.unlink()
    except OSError as exc:
        raise type(exc)(
            exc.errno, f"cannot write into {str(given)!r}: {exc.strerror or exc}"
        ) from None


def write_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, an fsync and a rename.

    A symlink is followed (its target is replaced, the link stays); a special file (a device
    such as ``/dev/null``, a FIFO) is written into, not replaced; a folder is refused. An
    :class:`OSError` names ``path``, not the temporary file (a missing folder, a folder in the
    way, no permission)."""
    given = Path(path)
    target = output_target(given)
    if target.exists() and not target.is_file():
        try:
            with open(target, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise _naming(exc, given, target) from None
        return
    tmp = _temporary_beside(target)
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        raise _naming(exc, given, target) from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _temporary_beside(target: Path) -> Path:
    return target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")


def _naming(exc: OSError, given: Path, target: Path) -> OSError:
    """``exc`` again, its message naming the user's path and the reason (not a temporary file)."""
    reason = exc.strerror or str(exc)
    if not target.parent.is_dir():
        reason = f"its folder {str(target.parent)!r} does not exist"
    return type(exc)(exc.errno, f"cannot write {str(given)!r}: {reason}")


def write_json(path: str | Path, document: Any, *, indent: int | None = None) -> None:
    """:func:`write_atomically` of ``document`` as JSON (NaN and infinity refused)."""
    write_atomically(path, json.dumps(document, indent=indent, allow_nan=False))
