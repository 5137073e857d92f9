"""The filter's small QP solved exactly, without a solver: ``min |u - u_nominal|_W^2`` subject to
rows ``c_k . u >= d_k`` and the box ``lo <= u <= hi``, ``W = diag(weights)``. Nothing here knows
``h`` or the chair; the rows come from :class:`casl.SafetyFilter`.

Rows that every input of the box satisfies are dropped first (most, far from the boundary).
Then:

* **no row left, or the clipped nominal meets them all**: it comes back (``active`` False; an
  in-box nominal comes back bit for bit);
* **one row**: the KKT conditions give ``u(lam) = clip(u_nominal + lam W^-1 c)`` with ``lam >=
  0``; ``phi(lam) = c . u(lam)`` is piecewise linear and non-decreasing with at most ``2 m``
  breakpoints, so walk them to the crossing of ``d`` and interpolate;
* **several rows** (two inputs): in the coordinates ``z = W^(1/2) u`` the problem is the
  projection of ``z_nominal`` onto a convex polygon, which lies on an edge (the projection onto
  one line) or at a vertex (where two lines cross). Rows enter one at a time, the most violated
  first; the nearest candidate of the rows so far is the optimum of a relaxation, so the first
  one that meets every row is the solution (one or two rows, mostly: neighbouring rim points
  give nearly the same row);
* **no bounded input meets every row** (``feasible`` False): the input returned is the one of the
  box whose worst row falls shortest in the rows' own unit (for one row, the box corner maximising
  ``c . u``; with several, the best of the candidates of the rows that proved it infeasible, the
  box's corners and its slowest inputs, each scored on every row, the slowest of those within a
  thousandth of the best), with the remaining ``violation``. Inputs with
  ``c_i = 0`` in a one-row problem are set to the bounded value nearest zero (a filter that cannot
  tell which way is safe stops rather than carrying on). The nominal input is never passed
  through silently.

On so few numbers a Python float operation (~30 ns) is far cheaper than a numpy call (about a
microsecond), so the rows come in as tuples of Python floats and are solved as such, first
checking whether the clipped nominal already meets them all.
"""

from __future__ import annotations

import math

import numpy as np

from casl.core.errors import InvalidConfig
from casl.core.kernel import Array


def _solve_rows(
    c: Array, d: Array, lo: Array, hi: Array, un: Array, inv_w: list[float], sqrt_w: Array
) -> tuple[list[float], float, bool, bool]:
    """``(u, violation, active, feasible)`` for min |u - un|_W^2 s.t. ``c u >= d`` and the box."""
    if c.shape[1] == 2:
        rows = list(zip(c[:, 0].tolist(), c[:, 1].tolist(), d.tolist(), strict=True))
        w2 = (sqrt_w * sqrt_w).tolist()
        return _solve_two(rows, lo.tolist(), hi.tolist(), un.tolist(), inv_w, w2)
    worst_case = np.minimum(c * lo, c * hi).sum(axis=1)
    rows_in = np.flatnonzero(worst_case < d)  # rows some box input violates; others never bind
    if len(rows_in) == 0:
        return np.minimum(np.maximum(un, lo), hi).tolist(), 0.0, False, True
    if len(rows_in) > 1:
        raise InvalidConfig("several rows need a two-input robot")
    i = int(rows_in[0])  # one barrier point: one row
    ci, di = c[i].tolist(), float(d[i])
    u, g, active, feasible = _solve(ci, di, lo.tolist(), hi.tolist(), un.tolist(), inv_w)
    return u, max(0.0, di - g), active, feasible


def _solve_two(
    rows: list[tuple[float, float, float]],
    lo: list[float],
    hi: list[float],
    un: list[float],
    inv_w: list[float],
    w2: list[float],
) -> tuple[list[float], float, bool, bool]:
    """:func:`_solve_rows` for two inputs on rows ``(c_k0, c_k1, d_k)`` as Python floats (on so
    few numbers a float operation costs ~30 ns, a numpy call ~1 us)."""
    (l0, l1), (h0, h1), (n0, n1) = lo, hi, un
    u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
    u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
    if all(a0 * u0 + a1 * u1 - di >= 0.0 for a0, a1, di in rows):
        return [u0, u1], 0.0, False, True  # the (clipped) nominal meets every row: most steps
    # rows some box input violates (the least of c . u over the box is below d); others never bind
    rows = [
        r
        for r in rows
        if (r[0] * l0 if r[0] >= 0 else r[0] * h0) + (r[1] * l1 if r[1] >= 0 else r[1] * h1) < r[2]
    ]
    if not rows:
        return [u0, u1], 0.0, False, True
    if len(rows) == 1:
        a0, a1, di = rows[0]
        u, g, active, feasible = _solve2([a0, a1], di, lo, hi, un, inv_w)
        return u, max(0.0, di - g), active, feasible
    return _solve_polygon(rows, lo, hi, un, w2)


def _solve_polygon(
    rows: list[tuple[float, float, float]],
    lo: list[float],
    hi: list[float],
    un: list[float],
    w2: list[float],
) -> tuple[list[float], float, bool, bool]:
    """Two inputs, several rows that bind (module docstring).

    Rows are added one at a time, the most violated first: the optimum over a subset of the rows
    is the optimum of a relaxation, so once it meets every row it is the solution (usually after
    one or two rows, as neighbouring barrier points give nearly the same row). Each subset is
    solved exactly by :func:`_best_candidate`."""
    box = lo, hi
    (l0, l1), (h0, h1) = box
    n0, n1 = un
    w0, w1 = w2
    inv_w = [1.0 / w0, 1.0 / w1]
    tol = 1e-9 * (1.0 + max(abs(r[2]) for r in rows))
    u0 = min(max(n0, l0), h0)
    u1 = min(max(n1, l1), h1)
    work: list[tuple[float, float, float]] = []
    # The candidates of ``work`` (:func:`_candidates`), kept as rows enter: (order, u0, u1) with
    # ``order`` their place in :func:`_candidates`'s list, and which of them meet all of ``work``.
    found: list[tuple[tuple[int, int, int], float, float]] = []
    meeting: list[tuple[float, tuple[int, int, int], float, float]] = []  # (cost, order, u0, u1)
    best: tuple[float, float] | None = (u0, u1)
    while best is not None:
        v0, v1 = best
        slacks = [a0 * v0 + a1 * v1 - di for a0, a1, di in rows]
        slack = min(slacks)
        if slack >= -tol:
            return list(best), max(0.0, -slack), bool(work), True
        row = rows[slacks.index(slack)]  # the most violated, the first on a tie
        if row in work:  # rounding: the subset's optimum misses its own row
            best = _best_candidate(rows, box, (n0, n1), (w0, w1), tol)
            if best is not None:
                return list(best), max(0.0, -_worst(rows, best)), True, True
            break
        a0, a1, di = row
        k = len(work)
        new: list[tuple[tuple[int, int, int], float, float]] = []
        (c0, c1), _, _, ok = _solve2([a0, a1], di, lo, hi, un, inv_w)
        if ok:
            new.append(((0, k, 0), c0, c1))
        for j, (b0, b1, dj) in enumerate(work):  # the crossing of rows j and k, as _candidates
            det = b0 * a1 - b1 * a0
            if abs(det) > 1e-12:
                c0, c1 = (dj * a1 - di * b1) / det, (b0 * di - a0 * dj) / det
                if l0 - 1e-9 <= c0 <= h0 + 1e-9 and l1 - 1e-9 <= c1 <= h1 + 1e-9:
                    new.append(((1, j, k), min(max(c0, l0), h0), min(max(c1, l1), h1)))
        meeting = [m for m in meeting if a0 * m[2] + a1 * m[3] - di >= -tol]
        work.append(row)
        for order, c0, c1 in new:
            if all(b0 * c0 + b1 * c1 - dj >= -tol for b0, b1, dj in work):
                cost = w0 * (c0 - n0) ** 2 + w1 * (c1 - n1) ** 2
                meeting.append((cost, order, c0, c1))
        found += new
        # the exact optimum over ``work`` and the box (:func:`_best_candidate`): the cheapest
        # candidate meeting every row of ``work``, the first in _candidates's order on a tie
        best = min(meeting)[2:] if meeting else None
    # No bounded input meets the rows in ``work``, so none meets them all.
    found.sort()
    return _least_violating(rows, [(c0, c1) for _, c0, c1 in found], box)


def _candidates(
    rows: list[tuple[float, float, float]],
    box: tuple[list[float], list[float]],
    un: tuple[float, float],
    w: tuple[float, float],
) -> list[tuple[float, float]]:
    """Each row's optimum with the box (:func:`_solve2`), and the crossings of two rows' lines
    inside the box: the optimum of a problem over ``rows`` has one or two rows active, so it is
    one of these."""
    (l0, l1), (h0, h1) = box
    inv_w = [1.0 / w[0], 1.0 / w[1]]
    tol = 1e-9
    out = []
    for a0, a1, di in rows:
        (u0, u1), _, _, ok = _solve2([a0, a1], di, [l0, l1], [h0, h1], list(un), inv_w)
        if ok:
            out.append((u0, u1))
    for i in range(len(rows)):
        a0, a1, di = rows[i]
        for b0, b1, dj in rows[i + 1 :]:
            det = a0 * b1 - a1 * b0
            if abs(det) > 1e-12:
                u0, u1 = (di * b1 - dj * a1) / det, (a0 * dj - b0 * di) / det
                if l0 - tol <= u0 <= h0 + tol and l1 - tol <= u1 <= h1 + tol:
                    out.append((min(max(u0, l0), h0), min(max(u1, l1), h1)))
    return out


def _best_candidate(
    rows: list[tuple[float, float, float]],
    box: tuple[list[float], list[float]],
    un: tuple[float, float],
    w: tuple[float, float],
    tol: float,
) -> tuple[float, float] | None:
    """The exact optimum over ``rows`` and the box: the cheapest candidate meeting every row;
    ``None`` if no bounded input does."""
    best, best_cost = None, math.inf
    for u0, u1 in _candidates(rows, box, un, w):
        if _worst(rows, (u0, u1)) >= -tol:
            cost = w[0] * (u0 - un[0]) ** 2 + w[1] * (u1 - un[1]) ** 2
            if cost < best_cost:
                best, best_cost = (u0, u1), cost
    return best


def _worst(rows: list[tuple[float, float, float]], u: tuple[float, float]) -> float:
    """The least ``c . u - d`` over ``rows``."""
    return min(a0 * u[0] + a1 * u[1] - di for a0, a1, di in rows)


def _least_violating(
    rows: list[tuple[float, float, float]],
    candidates: list[tuple[float, float]],
    box: tuple[list[float], list[float]],
) -> tuple[list[float], float, bool, bool]:
    """No bounded input meets every row: of ``candidates`` (those of the rows that showed it),
    the box's corners and its slowest inputs, the one whose worst row falls shortest, ``max_u
    min_k c_k . u - d_k`` in the rows' own unit (how much faster ``h`` falls than allowed); of
    those within a thousandth of it, the slowest. Scaled by each row's norm instead, a row where
    ``h`` is almost flat (floor no run covered) outweighed every other and sent the chair at full
    speed along its gradient, into something a metre or more away; the slowest of near-equals
    stops a chair that cannot tell which way is safe, as one row does (:func:`_solve2`)."""
    (l0, l1), (h0, h1) = box
    still0 = l0 if l0 > 0 else h0 if h0 < 0 else 0.0
    still1 = l1 if l1 > 0 else h1 if h1 < 0 else 0.0
    pool = [
        *candidates,
        (l0, l1),
        (l0, h1),
        (h0, l1),
        (h0, h1),
        (still0, still1),
        (still0, l1),
        (still0, h1),
    ]
    scores = [_worst(rows, u) for u in pool]
    top = max(scores)
    near = [
        u for u, score in zip(pool, scores, strict=True) if score >= top - 1e-3 * (1 + abs(top))
    ]
    best = min(near, key=lambda u: abs(u[0]))  # the first slowest on a tie
    return list(best), max(0.0, -_worst(rows, best)), True, False


def _solve(
    c: list[float], d: float, lo: list[float], hi: list[float], un: list[float], inv_w: list[float]
) -> tuple[list[float], float, bool, bool]:
    """``(u, c . u, active, feasible)`` for min |u - un|_W^2 s.t. ``c . u >= d``, ``lo <= u <=
    hi``."""
    m = len(c)
    u0 = [min(max(un[i], lo[i]), hi[i]) for i in range(m)]
    g0 = sum(c[i] * u0[i] for i in range(m))
    if g0 >= d:
        return u0, g0, False, True
    best = [
        hi[i] if c[i] > 0 else lo[i] if c[i] < 0 else min(max(0.0, lo[i]), hi[i]) for i in range(m)
    ]
    g_best = sum(c[i] * best[i] for i in range(m))
    if g_best < d:
        return best, g_best, True, False
    # phi(lam) = c . clip(un + lam e) rises from g0 < d to g_best >= d; find the crossing.
    e = [c[i] * inv_w[i] for i in range(m)]
    breaks = sorted(
        t
        for i in range(m)
        if e[i] != 0.0
        for t in ((lo[i] - un[i]) / e[i], (hi[i] - un[i]) / e[i])
        if t > 0.0
    )
    lam_prev, phi_prev = 0.0, g0
    for lam in breaks:
        phi = sum(c[i] * min(max(un[i] + lam * e[i], lo[i]), hi[i]) for i in range(m))
        if phi >= d:
            lam = lam_prev + (d - phi_prev) * (lam - lam_prev) / (phi - phi_prev)
            break
        lam_prev, phi_prev = lam, phi
    else:  # phi at the last break is g_best >= d in exact arithmetic; rounding: take that break
        # (the inputs that c moves at their bound, the others at the nominal's: not ``best``,
        # which sets an input c does not see to zero and would stop a turn on the spot)
        lam = breaks[-1] if breaks else 0.0
    u = [min(max(un[i] + lam * e[i], lo[i]), hi[i]) for i in range(m)]
    return u, sum(c[i] * u[i] for i in range(m)), True, True


def _solve2(
    c: list[float], d: float, lo: list[float], hi: list[float], un: list[float], inv_w: list[float]
) -> tuple[list[float], float, bool, bool]:
    """:func:`_solve` unrolled for two inputs (the filter's hot path; tests check they agree)."""
    c0, c1 = c
    l0, l1 = lo
    h0, h1 = hi
    n0, n1 = un
    u0 = l0 if n0 < l0 else h0 if n0 > h0 else n0
    u1 = l1 if n1 < l1 else h1 if n1 > h1 else n1
    g = c0 * u0 + c1 * u1
    if g >= d:
        return [u0, u1], g, False, True
    b0 = h0 if c0 > 0 else l0 if c0 < 0 else (l0 if l0 > 0 else h0 if h0 < 0 else 0.0)
    b1 = h1 if c1 > 0 else l1 if c1 < 0 else (l1 if l1 > 0 else h1 if h1 < 0 else 0.0)
    g_best = c0 * b0 + c1 * b1
    if g_best < d:
        return [b0, b1], g_best, True, False
    e0, e1 = c0 * inv_w[0], c1 * inv_w[1]
    breaks = []
    if e0 != 0.0:
        breaks += [t for t in ((l0 - n0) / e0, (h0 - n0) / e0) if t > 0.0]
    if e1 != 0.0:
        breaks += [t for t in ((l1 - n1) / e1, (h1 - n1) / e1) if t > 0.0]
    breaks.sort()
    lam_prev, phi_prev = 0.0, g
    for lam in breaks:
        a0, a1 = n0 + lam * e0, n1 + lam * e1
        phi = c0 * (l0 if a0 < l0 else h0 if a0 > h0 else a0) + c1 * (
            l1 if a1 < l1 else h1 if a1 > h1 else a1
        )
        if phi >= d:
            lam = lam_prev + (d - phi_prev) * (lam - lam_prev) / (phi - phi_prev)
            break
        lam_prev, phi_prev = lam, phi
    else:  # rounding: the last break, as in _solve
        lam = breaks[-1] if breaks else 0.0
    a0, a1 = n0 + lam * e0, n1 + lam * e1
    u0 = l0 if a0 < l0 else h0 if a0 > h0 else a0
    u1 = l1 if a1 < l1 else h1 if a1 > h1 else a1
    return [u0, u1], c0 * u0 + c1 * u1, True, True
