"""Types of the compiled filter step (casl/filter/_step.c; built by casl.filter.compiled)."""

from collections.abc import Sequence
from typing import Any

class Step:
    def __init__(
        self,
        lattices: Sequence[tuple[float | int | Any, ...]],
        sectors: Sequence[tuple[int, Any, Any, Any, bytes]],
        cuts: Sequence[float],
        bias: float,
        alpha: float,
        alpha_level: float,
        level: float,
        recovery: float,
        hold: float,
        front_level: float,
        creep: float,
        w0: float,
        w1: float,
        iw0: float,
        iw1: float,
    ) -> None: ...
    def step(
        self,
        x: float,
        y: float,
        heading: float,
        l0: float,
        l1: float,
        h0: float,
        h1: float,
        n0: float,
        n1: float,
        /,
    ) -> tuple[float, float, float, bool, bool, float]: ...
    def rows(self, x: float, y: float, heading: float, /) -> tuple[float, ...]: ...

class PointStep:
    """The planar single integrator's step: ``k`` barrier points at ``x + offsets``."""

    def __init__(
        self,
        lattices: Sequence[tuple[float | int | Any, ...]],
        k: int,
        offsets_x: Any,
        offsets_y: Any,
        bias: float,
        alpha: float,
        level: float,
        recovery: float,
        hold: float,
        w0: float,
        w1: float,
        iw0: float,
        iw1: float,
    ) -> None: ...
    def step(
        self,
        x: float,
        y: float,
        l0: float,
        l1: float,
        h0: float,
        h1: float,
        n0: float,
        n1: float,
        dt: float,
        /,
    ) -> tuple[float, float, float, bool, bool, float]: ...
    def rows(self, x: float, y: float, /) -> tuple[float, ...]: ...
