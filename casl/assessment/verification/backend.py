"""Where the verification's per-cell arithmetic runs: compiled
(:mod:`casl.assessment.verification.compiled`) or numpy (the reference), chosen here and only here,
once per :func:`casl.verify` call from :attr:`VerifyConfig.backend` (:mod:`casl.core.backends`). The
choice rides on the floor (``_Floor.compiled``), which every step that reads cells is given; this
module holds the one branch that reads squares (:func:`square_range`), and
:func:`casl.assessment.verification.classify._classify` the one that decides cells
(:func:`compiled_cells`)."""

from __future__ import annotations

from casl.assessment.verification import compiled
from casl.assessment.verification.assist import _Points
from casl.assessment.verification.floor import (
    Extremes,
    _Floor,
    _heading_ranges,
    _Pack,
    _square_range,
)
from casl.core.backends import use_compiled
from casl.core.kernel import Array

BACKENDS = compiled.BACKENDS  # what ``VerifyConfig(backend=...)`` can name here


def chosen(backend: str) -> bool:
    """Whether ``backend`` runs the cells compiled here (``"compiled"`` where the extension is
    missing raises :class:`casl.core.errors.BackendUnavailable`)."""
    return use_compiled(backend, compiled.AVAILABLE, "verification cells")


def compiled_cells(pack: _Pack) -> bool:
    """Whether the cells of ``pack``'s floor are decided in C (:func:`compiled.classify`)."""
    return bool(pack.floor.compiled) and compiled.AVAILABLE


def square_range(
    floor: _Floor,
    pts: _Points,
    lo: Array,
    side: float,
    dth: float,
    extremes: Extremes | None = None,
) -> Array:
    """:func:`casl.assessment.verification.floor._square_range`, on the floor's backend: compiled,
    each window's extreme read off its squares (:func:`compiled.starts`, :func:`compiled.windows`:
    the same values, no running extremes); else numpy's running extremes."""
    if not (floor.compiled and compiled.AVAILABLE and len(lo)):
        return _square_range(floor, pts, lo, side, dth, extremes)
    cos, sin = _heading_ranges(pts, lo, dth)
    a0, b0, wa, wb = compiled.starts(floor, pts, lo, side, cos, sin)
    return compiled.windows(floor, a0, b0, wa, wb, pts.learned)


__all__ = ["BACKENDS", "chosen", "compiled_cells", "square_range"]
