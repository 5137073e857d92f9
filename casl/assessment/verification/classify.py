"""Each cell's status from the bounds: ``outside``, ``certified``, ``violated`` or ``unknown``
(:func:`_classify`), with a cell left unknown tried as two heading halves (:func:`_decide`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from casl.assessment.verification import compiled
from casl.assessment.verification.assist import _Assist
from casl.assessment.verification.backend import compiled_cells
from casl.assessment.verification.bounds import (
    _best,
    _Cells,
    _expand,
    _h_range,
    _penalties,
    _row_bounds,
    _screen,
    _take,
)
from casl.assessment.verification.config import CERTIFIED, OUTSIDE, UNKNOWN, VIOLATED
from casl.assessment.verification.floor import _Pack
from casl.assessment.verification.rows import feasible_rows
from casl.core.kernel import Array

TRIES = 3  # candidates per cell whose bounds are computed (the best by the screen)
VIOLATION_ROWS = 8  # the tightest rows a violation is looked for with (fewer: a relaxation)


def _decide(
    pack: _Pack,
    a: _Assist,
    lo: Array,
    side: float,
    dth: float,
    best: NDArray[np.int64] | None,
    depth: int,
    hsq: Array | None,
) -> tuple[NDArray[np.int8], Array, NDArray[np.int64], Array]:
    """:func:`_classify`, and a cell it leaves unknown split in two over the heading, ``depth``
    times over: a cell whose parts are each certified or outside is certified (every state of it
    in ``S`` admits an input, not necessarily the same one), outside if all are; violated if one
    is (with its witness)."""
    status, witness, best, tight = _classify(pack, a, lo, side, dth, best, hsq)
    open_ = np.flatnonzero(status == UNKNOWN)
    if depth == 0 or not len(open_):
        return status, witness, best, tight
    n = len(open_)
    halves = np.concatenate([lo[open_], lo[open_] + np.array([0.0, 0.0, dth / 2])])
    twice = np.concatenate([tight[open_]] * 2)
    hs, hw, _, _ = _decide(
        pack, a, halves, side, dth / 2, np.concatenate([best[open_]] * 2), depth - 1, twice
    )
    first, second = hs[:n], hs[n:]
    settled = (first == CERTIFIED) | (first == OUTSIDE)
    settled &= (second == CERTIFIED) | (second == OUTSIDE)
    st = np.where(settled, CERTIFIED, UNKNOWN).astype(np.int8)
    st[(first == OUTSIDE) & (second == OUTSIDE)] = OUTSIDE
    wit = np.where((first == VIOLATED)[:, None], hw[:n], hw[n:])
    bad = (first == VIOLATED) | (second == VIOLATED)
    st[bad] = VIOLATED
    status[open_] = st
    witness[open_[bad]] = wit[bad]
    return status, witness, best, tight


def _classify(
    pack: _Pack,
    a: _Assist,
    lo: Array,
    side: float,
    dth: float,
    best: NDArray[np.int64] | None = None,
    hsq: Array | None = None,
) -> tuple[NDArray[np.int8], Array, NDArray[np.int64], Array]:
    """``outside``, ``certified``, ``violated`` or ``unknown`` for each cell (the package
    docstring, :mod:`casl.assessment.verification`), the witness of each violated one (its centre
    state; NaN for the others) and the candidates bounded, ``(n, TRIES)`` indices into
    ``a.candidates``: ``best``'s (the whole cell's, for its heading halves), or without it the
    best by :func:`_screen`; and the tightest bounds of ``h`` over the points' boxes
    (:func:`_square_range`'s kind, ``(n, K)``), of ``hsq`` (a parent's, or the squares') and
    the cell's own."""
    p = a.pts
    status = np.full(len(lo), UNKNOWN, np.int8)
    witness = np.full((len(lo), 3), np.nan)
    if best is None:
        best = np.zeros((len(lo), TRIES), np.int64)
        screen = True
    else:
        screen = False
    tight = np.where(p.learned, np.inf, -np.inf) * np.ones((len(lo), 1)) if hsq is None else hsq
    # The squares' bounds first (no expansion), then the cells' own for the rest.
    status[(tight[:, p.learned] < a.level).any(axis=1)] = OUTSIDE
    status[(status == UNKNOWN) & (tight[:, ~p.learned] >= a.level).all(axis=1)] = CERTIFIED
    rest = np.flatnonzero(status == UNKNOWN)
    if not len(rest):
        return status, witness, best, tight
    tight = np.array(tight)  # this call's own: narrowed below
    if compiled_cells(pack):  # each cell start to end in C, by the steps of _band
        by_input, by_cell = _penalties(a, lo[rest], dth)
        status[rest], best[rest] = compiled.classify(
            pack,
            a,
            lo[rest],
            side,
            dth,
            tight,
            rest,
            by_input,
            by_cell,
            None if screen else best[rest],
            TRIES,
            VIOLATION_ROWS,
        )
    else:
        _band(pack, a, lo, side, dth, rest, status, screen, best, tight)
    bad = np.flatnonzero(status == VIOLATED)
    witness[bad] = lo[bad] + np.array([side / 2, side / 2, dth / 2])
    return status, witness, best, tight


def _band(
    pack: _Pack,
    a: _Assist,
    lo: Array,
    side: float,
    dth: float,
    rest: NDArray[np.int64],
    status: NDArray[np.int8],
    screen: bool,
    best: NDArray[np.int64],
    tight: Array,
) -> None:
    """:func:`_classify` of the cells ``rest`` that the squares' bounds leave open, in numpy (the
    reference the compiled cells are held to): their Taylor data and range of ``h``, narrowed by
    ``tight``'s rows (which take the narrowed bounds); outside, or certified by stopping; for the
    rest (the band), the candidates screened into ``best`` (if ``screen``; else its own), their rows
    bounded, and a violation sought where no tried input's rows hold even at the centre.
    ``status``, ``best`` and ``tight`` are written in place."""
    p = a.pts
    taylor = _expand(pack, a, lo[rest], side, dth)
    hlo, hhi = _h_range(taylor, a)
    hhi = np.where(p.learned, np.minimum(hhi, tight[rest]), hhi)
    hlo = np.where(p.learned, hlo, np.maximum(hlo, tight[rest]))
    tight[rest] = np.where(p.learned, hhi, hlo)
    outside = np.asarray((hhi[:, p.learned] < a.level).any(axis=1))
    stop = ~outside & (hlo[:, ~p.learned] >= a.level).all(axis=1)
    status[rest[outside]] = OUTSIDE
    status[rest[stop]] = CERTIFIED
    keep = ~outside & ~stop
    band, hlo = rest[keep], hlo[keep]
    if not len(band):
        return
    rows = np.flatnonzero(keep)  # the band's rows of taylor
    whole = len(band) == len(rest)
    by_input, by_cell = _penalties(a, lo[band], dth)  # (K, U), (n, K)
    if screen:
        best[band] = _best(_screen(taylor, a, by_input, by_cell, None if whole else rows), TRIES)
    tries = best[band]
    sub = taylor if whole else _take(taylor, rows)
    bound, value = _row_bounds(sub, a, a.candidates[tries], hlo)  # (n, m, K)
    free = (by_input.T[tries] + by_cell[:, None, :]).astype(float)
    bound += free  # the arrays are this call's own: lifted in place
    value += free
    ok = (bound.min(axis=2) >= 0).any(axis=1)
    near = (value.min(axis=2) >= 0).any(axis=1)
    status[band[ok]] = CERTIFIED
    # Look for a violation at the centres of the others where no tried input meets the rows.
    others = np.flatnonzero(~ok & ~near)
    if len(others):
        bad = _violated(_take(taylor, rows[others]), a)
        status[band[others][bad]] = VIOLATED


def _violated(c: _Cells, a: _Assist) -> NDArray[np.bool_]:
    """Whether each cell's centre state is provably in ``S`` with no bounded input meeting the
    filter's rows there: its rows from the nodes' Taylor data, each relaxed by its error (and a
    rear row whose use is in doubt dropped), still infeasible (:func:`feasible_rows`)."""
    p = a.pts
    in_s = (c.hc[:, p.learned] - c.eh[:, p.learned] >= a.level).all(axis=1)
    rows = np.stack([c.ge, p.ahead * c.gp], axis=-1)  # (n, K, 2)
    reach = np.max(np.abs(np.stack([a.u_min, a.u_max])), axis=0)
    d = -a.phi(c.hc + c.eh - a.level) - c.eg * (reach[0] + p.ahead * reach[1]) - 1e-7
    behind = (
        p.rims[None, :, 0] * np.cos(c.theta)[:, None]
        + p.rims[None, :, 1] * np.sin(c.theta)[:, None]
    )
    sure = (behind < -1e-9) & (c.ge > c.eg)  # a rear row surely in use
    used = ~p.rear[None, :] | sure
    # Only rows some input of the box can fail matter; at most the 6 tightest of them.
    worst = np.minimum(rows[..., 0] * a.u_min[0], rows[..., 0] * a.u_max[0]) + np.minimum(
        rows[..., 1] * a.u_min[1], rows[..., 1] * a.u_max[1]
    )
    need = used & (worst < d)
    slack = np.where(need, worst - d, np.inf)
    k = min(int(need.sum(axis=1).max(initial=0)), VIOLATION_ROWS)
    if k == 0:
        return np.zeros(len(d), bool)
    order = np.argsort(slack, axis=1)[:, :k]
    pick = np.take_along_axis
    cc = pick(rows, order[..., None], axis=1)
    dd = pick(d, order, axis=1)
    uu = pick(need, order, axis=1)
    # A candidate input meeting every row proves a cell feasible; the exact test (which would
    # find it too) is left for the cells of S that no candidate shows feasible.
    n = len(cc)
    slack = (cc.reshape(-1, 2) @ a.candidates.T).reshape(n, k, -1) - dd[..., None]  # (n, k, U)
    shown = np.all((slack >= 0.0) | ~uu[..., None], axis=1).any(axis=1)
    test = np.flatnonzero(in_s & ~shown)
    out = np.zeros(len(d), bool)
    out[test] = ~feasible_rows(cc[test], dd[test], uu[test], a.u_min, a.u_max)
    return out
