"""Exceptions raised by the casl library, and :func:`first_error`, which says a pydantic
validation error in casl's words.

The errors the library raises on purpose derive from :class:`CaslError` and from the built-in
exception they refine, so callers can catch either. The app turns them into messages for the user;
the CLI into one line and exit code 2. Every way data comes in raises one: a :class:`casl.Dataset`
or :class:`casl.Demonstration` built in memory, :func:`casl.load_dataset`, the importers
(:mod:`casl.data.importers`), a dynamics built with bad bounds or parameters
(:class:`InvalidConfig`, also a :class:`ValueError`), a model file. What does not derive from it:

* :class:`pydantic.ValidationError` (a :class:`ValueError`) from building a configuration model
  directly (``FitConfig(C=-1)``, ``WheelchairConfig(...)``, ``RewardConfig(...)``); the file
  loaders and the CLI translate it into :class:`InvalidFile` / :class:`InvalidConfig`;
* :class:`OSError` from writing a file (its message names the path) and programming errors
  (:class:`TypeError` for a ``ProfileStore`` not made by ``Store.open_profile``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


class CaslError(Exception):
    """Base class of every error the casl library raises on purpose."""


def _located(message: str, **where: str | None) -> str:
    """``message`` prefixed with where it happened: ``demonstration 'r1', field 'dt': ...``."""
    parts = [f"{kind} {value!r}" for kind, value in where.items() if value is not None]
    return (", ".join(parts) + ": " + message) if parts else message


class InvalidDemonstration(CaslError, ValueError):
    """A demonstration or dataset violates the data contract (shapes, finiteness, rewards,
    labels)."""

    def __init__(self, message: str, *, demonstration: str | None = None, field: str | None = None):
        super().__init__(_located(message, demonstration=demonstration, field=field))
        self.demonstration = demonstration
        self.field = field


class InvalidFile(CaslError, ValueError):
    """A file could not be read as the format it claims (bad JSON, wrong format tag, bad field)."""


class InvalidModel(InvalidFile):
    """A model file or object is not a usable ``casl.model/v1`` safety model."""


class InvalidConfig(CaslError, ValueError):
    """A configuration value is out of its documented range."""


class BackendUnavailable(InvalidConfig):
    """A backend was asked for that this installation does not have (:mod:`casl.core.backends`)."""


class FitError(CaslError, RuntimeError):
    """The safety program could not be solved to a usable model; the message says why and what to
    try."""

    def __init__(self, message: str, *, status: str | None = None):
        super().__init__(message)
        self.status = status


class InvalidWorld(InvalidFile):
    """A world file does not follow the ``casl.world/v1`` schema; ``field`` names the culprit."""

    def __init__(self, message: str, *, world: str | None = None, field: str | None = None):
        super().__init__(_located(message, world=world, field=field))
        self.world = world
        self.field = field


class SimulationDone(CaslError, RuntimeError):
    """The simulated run is over (collision, goal or time limit): call ``reset()`` to drive
    again."""


class StorageError(CaslError, RuntimeError):
    """The SQLite store refused an operation (missing profile, locked profile, bad PIN, ...)."""


class ProfileNotFound(StorageError, LookupError):
    """No profile has this name (or it was deleted while a handle on it was open)."""

    def __init__(self, message: str, *, name: str | None = None):
        super().__init__(message)
        self.name = name


class ProfileExists(StorageError, ValueError):
    """A profile of this name (letter case ignored) exists already."""

    def __init__(self, message: str, *, name: str | None = None):
        super().__init__(message)
        self.name = name


class InvalidProfileName(StorageError, ValueError):
    """A profile name breaks the naming rule (length, allowed characters)."""


class WrongPin(StorageError, PermissionError):
    """The PIN given does not open the profile."""


class PinRequired(WrongPin):
    """The profile has a PIN and none was given (not counted as a wrong attempt)."""


class ProfileLocked(StorageError, PermissionError):
    """Too many wrong PINs: the profile refuses every PIN until ``until`` (seconds since the
    epoch)."""

    def __init__(self, name: str, until: float, now: float, *, after_wrong_pin: bool = False):
        wait = max(0.0, until - now)
        minutes = f"{wait / 60:.0f} min" if wait >= 90 else f"{wait:.0f} s"
        cause = "wrong PIN; " if after_wrong_pin else ""
        super().__init__(
            f"{cause}profile {name!r} is locked after repeated wrong PINs; try again in {minutes}"
        )
        self.name = name
        self.until = until


class RunNotFound(StorageError, LookupError):
    """The profile holds no run of this id (another profile's run ids count as absent)."""


class SessionNotFound(StorageError, LookupError):
    """The profile holds no session of this id."""


@dataclass(frozen=True)
class FirstError:
    """The first error of a :class:`pydantic.ValidationError`, ready to be said in casl's words."""

    loc: tuple[int | str, ...]  # where in the document: ("demonstrations", 0, "dt")
    message: str  # pydantic's message without its "Value error, " prefix
    cause: BaseException | None  # the exception a validator raised, if one did
    kind: str = ""  # pydantic's error type: "missing", "extra_forbidden", ...

    @property
    def where(self) -> str:
        """``loc`` joined with dots: ``demonstrations.0.dt``."""
        return ".".join(str(part) for part in self.loc)


def first_error(exc: Any) -> FirstError:
    """The first error of ``exc`` (a :class:`pydantic.ValidationError`, anything with
    ``errors()``), the one place casl reads pydantic's error records."""
    err = exc.errors()[0]
    cause = err.get("ctx", {}).get("error")
    return FirstError(
        loc=tuple(err["loc"]),
        message=str(err["msg"]).removeprefix("Value error, "),
        cause=cause if isinstance(cause, BaseException) else None,
        kind=str(err.get("type", "")),
    )


class WorldMismatch(InvalidConfig):
    """The runs were not driven in the world given (another name, or off its floor)."""


class NoSuggestion(CaslError, RuntimeError):
    """Nothing can be suggested; the message says why."""
