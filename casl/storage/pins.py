"""PINs: salted ``hashlib.scrypt`` hashes compared with ``hmac.compare_digest``, and the lockout.

A hash is stored as ``scrypt$n$r$p$<salt b64>$<key b64>`` (n=2**14, r=8, p=1, a fresh 16-byte salt,
32-byte key). After :data:`MAX_PIN_ATTEMPTS` wrong PINs in a row a profile is locked for
:data:`LOCKOUT_SECONDS`; each further lockout in a row doubles it, up to
:data:`MAX_LOCKOUT_SECONDS`. While locked even the right PIN is refused. The counters are columns of
``profiles`` (``pin_failures``, ``pin_lockouts``, ``locked_until``), so they survive restarts; the
right PIN resets them.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
from collections.abc import Callable, Mapping
from typing import Any

from sqlite_utils import Database

from casl.core.errors import InvalidConfig, PinRequired, ProfileLocked, StorageError, WrongPin

MAX_PIN_ATTEMPTS = 5
LOCKOUT_SECONDS = 300.0
MAX_LOCKOUT_SECONDS = 86_400.0
PIN_MIN, PIN_MAX = 4, 64
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}


def check_pin(pin: object) -> str:
    """A new PIN: 4 to 64 printable characters, else :class:`InvalidConfig`."""
    if not isinstance(pin, str) or not PIN_MIN <= len(pin) <= PIN_MAX or not pin.isprintable():
        raise InvalidConfig(f"a PIN must be {PIN_MIN} to {PIN_MAX} printable characters")
    return pin


def hash_pin(
    pin: str,
    salt: bytes | None = None,
    n: int = _SCRYPT["n"],
    r: int = _SCRYPT["r"],
    p: int = _SCRYPT["p"],
) -> str:
    """The stored form of ``pin`` (a fresh salt unless one is given)."""
    salt = salt if salt is not None else secrets.token_bytes(16)
    digest = hashlib.scrypt(pin.encode(), salt=salt, n=n, r=r, p=p, dklen=32, maxmem=64 * 2**20)
    b64 = base64.b64encode
    return f"scrypt${n}${r}${p}${b64(salt).decode()}${b64(digest).decode()}"


def new_pin_hash(pin: str | None) -> str | None:
    """The hash to store for a PIN being set (checked first); None for no PIN."""
    return hash_pin(check_pin(pin)) if pin is not None else None


def pin_matches(pin: str, stored: str) -> bool:
    """Whether ``pin`` gives the ``stored`` hash, compared in constant time."""
    try:
        scheme, n, r, p, salt, digest = stored.split("$")
        if scheme != "scrypt":
            raise ValueError(scheme)
        candidate = hash_pin(pin, base64.b64decode(salt), int(n), int(r), int(p))
    except ValueError as exc:
        raise StorageError("the stored PIN hash is unreadable; reset the PIN") from exc
    return hmac.compare_digest(candidate.rsplit("$", 1)[1].encode(), digest.encode())


def set_pin_hash(db: Database, profile_id: int, pin_hash: str | None) -> None:
    """Store a profile's PIN hash (None: no PIN) and reset its lockout counters."""
    db.execute(
        "UPDATE profiles SET pin_hash = ?, pin_failures = 0, pin_lockouts = 0, "
        "locked_until = NULL WHERE id = ?",
        [pin_hash, profile_id],
    )


def admit(
    db: Database, row: Mapping[str, Any], pin: str | None, clock: Callable[[], float]
) -> None:
    """Return if ``pin`` opens the profile of ``row`` now (``clock``: s since the epoch); else
    count the attempt in ``db`` and raise :class:`ProfileLocked`, :class:`PinRequired` or
    :class:`WrongPin`. Call inside a write transaction, and commit it even when this raises."""
    if row["pin_hash"] is None:
        return
    now = clock()
    if row["locked_until"] is not None and row["locked_until"] > now:
        raise ProfileLocked(row["name"], row["locked_until"], now)
    if pin is None:
        raise PinRequired(f"profile {row['name']!r} needs its PIN")
    if not isinstance(pin, str) or len(pin) > PIN_MAX or not pin_matches(pin, row["pin_hash"]):
        failures = row["pin_failures"] + 1
        if failures >= MAX_PIN_ATTEMPTS:
            lockout = min(LOCKOUT_SECONDS * 2 ** row["pin_lockouts"], MAX_LOCKOUT_SECONDS)
            db.execute(
                "UPDATE profiles SET pin_failures = 0, pin_lockouts = pin_lockouts + 1, "
                "locked_until = ? WHERE id = ?",
                [now + lockout, row["id"]],
            )
            raise ProfileLocked(row["name"], now + lockout, now, after_wrong_pin=True)
        db.execute("UPDATE profiles SET pin_failures = ? WHERE id = ?", [failures, row["id"]])
        left = MAX_PIN_ATTEMPTS - failures
        raise WrongPin(
            f"wrong PIN for profile {row['name']!r}; {left} more "
            f"{'try' if left == 1 else 'tries'} before it locks"
        )
    if row["pin_failures"] or row["pin_lockouts"] or row["locked_until"] is not None:
        db.execute(
            "UPDATE profiles SET pin_failures = 0, pin_lockouts = 0, locked_until = NULL "
            "WHERE id = ?",
            [row["id"]],
        )
