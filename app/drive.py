"""The driver's command, from pad buttons, keys and the joystick, with a dead-man timeout.

viser reports no key-up and no continuous "button is down" state, only events: a pad button's
``on_hold`` fires about every 50 ms while pressed and ``on_click`` on release; a hotkey fires on
key-down and then by the keyboard's auto-repeat (about 30 Hz, after a delay of 0.3-0.7 s); the
joystick's drag updates arrive at about 20 Hz and an ``end`` at release. So every input *latches*
its direction until a deadline, and each new event pushes the deadline on. A release clears the
latch at once; a lost release (a closed tab, a blurred window, a key released with no event)
stops the chair when the deadline passes: that is the dead-man.

Keys: a held key sends key-down, then nothing for the keyboard's repeat delay (0.3-0.7 s), then
repeats at about 30 Hz. A tap and a hold look alike until the first repeat, so the first press of
a *turn* key latches only ``turn_tap`` (0.15 s: about 7 degrees of turn with the chair's turn
acceleration), and every repeat (an event for the same direction within ``repeat_window`` of the
last one) latches ``repeat_timeout`` (0.2 s): a tap turns a few degrees, a held key turns on
after the repeat delay, with one short pause. The first press of forward or reverse latches
``key_timeout`` (0.7 s), so a held key drives through the repeat delay without a stutter (a
forward tap matters less: the chair barely gets going). Once the repeats stop (a key released,
the window losing focus) the latch runs out within ``repeat_timeout``, or ``key_timeout`` after
the first press. Most keyboards auto-repeat only the last key pressed, so two held keys do not
combine; the diagonal keys (forward-left, forward-right) exist for that.

The command is ``(speed, turn)`` in ``[-1, 1]``: ``speed > 0`` forward, ``turn > 0`` to the left
(anticlockwise). :class:`DriveInput` is thread-safe.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Literal

Direction = Literal["forward", "reverse", "left", "right"]
DIRECTIONS: tuple[Direction, ...] = ("forward", "reverse", "left", "right")


class DriveInput:
    """Latched directions with deadlines (see the module docstring)."""

    def __init__(
        self,
        *,
        timeout: float = 0.5,
        key_timeout: float = 0.7,
        turn_tap: float = 0.15,
        repeat_timeout: float = 0.2,
        repeat_window: float = 0.8,
        clock: Callable[[], float] = time.monotonic,
    ):
        if not all(t > 0 for t in (timeout, key_timeout, turn_tap, repeat_timeout, repeat_window)):
            raise ValueError("timeouts must be positive")
        self.timeout = float(timeout)
        self.key_timeout = float(key_timeout)
        self.turn_tap = float(turn_tap)
        self.repeat_timeout = float(repeat_timeout)
        self.repeat_window = float(repeat_window)
        self._key_seen: dict[Direction, float] = {}
        self._clock = clock
        self._lock = threading.Lock()
        self._until: dict[Direction, float] = {}
        self._stick: tuple[float, float] = (0.0, 0.0)
        self._stick_until = -math.inf
        self._last_input = -math.inf

    def hold(self, *directions: Direction) -> None:
        """A pad button is (still) held: latch its direction for ``timeout``."""
        self._latch(directions, self.timeout)

    def key(self, *directions: Direction) -> None:
        """A key went down or auto-repeated: latch as the module docstring says."""
        now = self._clock()
        with self._lock:
            for d in directions:
                if d not in DIRECTIONS:
                    raise ValueError(f"unknown direction {d!r}")
                repeat = now - self._key_seen.get(d, -math.inf) <= self.repeat_window
                self._key_seen[d] = now
                if repeat:
                    duration = self.repeat_timeout
                else:
                    duration = self.turn_tap if d in ("left", "right") else self.key_timeout
                self._until[d] = max(self._until.get(d, -math.inf), now + duration)
            self._last_input = now

    def _latch(self, directions: tuple[Direction, ...], duration: float) -> None:
        now = self._clock()
        with self._lock:
            for d in directions:
                if d not in DIRECTIONS:
                    raise ValueError(f"unknown direction {d!r}")
                self._until[d] = max(self._until.get(d, -math.inf), now + duration)
            self._last_input = now

    def release(self, *directions: Direction) -> None:
        """A pad button was released: drop its latch now."""
        with self._lock:
            for d in directions:
                self._until.pop(d, None)

    def joystick(self, speed: float, turn: float) -> None:
        """The joystick is deflected: ``speed``, ``turn`` in ``[-1, 1]`` (clipped), for ``timeout``."""
        if not (math.isfinite(speed) and math.isfinite(turn)):
            return
        now = self._clock()
        with self._lock:
            self._stick = (max(-1.0, min(1.0, speed)), max(-1.0, min(1.0, turn)))
            self._stick_until = now + self.timeout
            self._last_input = now

    def joystick_end(self) -> None:
        with self._lock:
            self._stick = (0.0, 0.0)
            self._stick_until = -math.inf

    def stop(self) -> None:
        """Drop every latch (a stop key, a new run, a world change)."""
        with self._lock:
            self._until.clear()
            self._key_seen.clear()
            self._stick = (0.0, 0.0)
            self._stick_until = -math.inf

    def command(self, now: float | None = None) -> tuple[float, float]:
        """``(speed, turn)`` now: the joystick if it is live, else the latched directions."""
        t = self._clock() if now is None else now
        with self._lock:
            if t < self._stick_until:
                return self._stick
            live = {d for d, until in self._until.items() if t < until}
        speed = float(("forward" in live) - ("reverse" in live))
        turn = float(("left" in live) - ("right" in live))
        return speed, turn

    @property
    def active(self) -> bool:
        return self.command() != (0.0, 0.0)

    def seconds_since_input(self, now: float | None = None) -> float:
        t = self._clock() if now is None else now
        with self._lock:
            return t - self._last_input


__all__ = ["DIRECTIONS", "Direction", "DriveInput"]
