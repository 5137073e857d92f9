"""Verify the learned safety: where the assist can keep its promise, and where ``h`` says safe but
the chair would touch something.

The assist is ``casl.SafetyFilter(model)``: with ``p_k(x)`` the barrier points of the state ``x =
(x, y, heading)``, ``w_k(x, u) = pdot_k`` their velocities and ``S = {x : h(p_k(x)) >= level`` at
every *learned* point ``k}`` (the chair's footprint in the learned safe set), it asks for an input
of the box ``u_min <= u <= u_max`` meeting every row of :meth:`casl.SafetyFilter.barrier_condition`

    g_k(x, u) = grad h(p_k) . w_k(x, u) + phi(h(p_k) - level) >= 0,

(``phi(s) = alpha s`` above the level, ``recovery s`` below: :class:`casl.FilterConfig`)

the rims carried ahead (to the look-ahead point and halfway) always, a rim point of the footprint
only while it lies behind the heading and reversing would lower ``h`` there (``casl.filter``).
:func:`verify` covers the world's floor by a grid of cells ``cell x cell`` over ``(x, y)`` and
``headings`` cells over the heading, and gives each cell a status:

* ``outside``: no state of the cell is in ``S`` (an upper bound of ``h`` at some learned point,
  over the whole cell, is below ``level``);
* ``certified``: every state of the cell that lies in ``S`` admits a bounded input meeting every
  row. Proved for one input ``u`` of a small candidate set over the whole cell (or over each of
  its two heading halves), with a lower bound of each row over the cell, never a sample
  (:mod:`casl.assessment.verification.bounds`). The candidates bounded are the three best by a screen of
  each cell (its heading halves keep its choice; the choice is a guess, the proof is not). Rows of
  learned points need no bound for ``u = 0`` or, on the footprint's rim, for ``v >= 0``: on
  ``S`` their ``h >= level``, and the filter keeps such a row only where ``grad h . heading >
  0``. So a cell whose rims carried ahead have ``min h >= level`` is certified by ``u = 0`` (the
  chair can stop);
* ``violated``: at the cell's centre, in ``S``, no bounded input meets the rows: the rows from
  the nodes' Taylor data, each relaxed by its error bound (a rear row whose use is in doubt
  dropped), are still infeasible by an exact two-input test (some vertex of the polygon ``box &
  {C u >= d}`` meets them all, :func:`feasible_rows`); ``witness`` gives the state. Such a cell
  is not bisected further;
* ``unknown``: neither, down to ``min_cell`` (cells are bisected in ``x``, ``y`` and heading).

**False-safe**: a cell is flagged when some state of it might be in ``S`` while the chair's
footprint overlaps an obstacle or leaves the floor (:mod:`casl.assessment.verification.false_safe`).

The modules, each building on those before it: ``config`` (:class:`VerifyConfig`, the
statuses), ``assist`` (the filter's points and settings), ``grid`` (the cells' geometry),
``floor`` (bounds of ``h`` over a floor grid's squares), ``bounds`` (of ``h`` and of the rows
over a cell), ``rows`` (the exact rows and feasibility test), ``classify`` (a cell's status),
``bisection`` (the cells refined down to ``min_cell``), ``margins`` (the training data's),
``result`` (:class:`Verification`), ``false_safe`` and ``checks`` (what is refused);
:func:`verify`, here, runs them.
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from casl.assessment.verification.assist import _Assist, _candidates, _Points, _tail
from casl.assessment.verification.backend import BACKENDS as _BACKENDS
from casl.assessment.verification.backend import chosen
from casl.assessment.verification.bisection import _bisect
from casl.assessment.verification.checks import _check, _memory, check_cell
from casl.assessment.verification.config import STATUSES, VERIFICATION_FORMAT, VerifyConfig
from casl.assessment.verification.false_safe import _false_safe, _flagged, _regions
from casl.assessment.verification.floor import _Floor
from casl.assessment.verification.margins import Margins, Worst, margins
from casl.assessment.verification.result import Region, Verification
from casl.assessment.verification.rows import feasible_rows
from casl.core.errors import InvalidConfig
from casl.core.model import SafetyModel
from casl.data.world import World
from casl.filter import FilterConfig, SafetyFilter

# isort: split
# The other names the one module had (the statuses' indices, the tuning constants) and the private
# ones the tests read, re-exported (``X as X``) so that every import of them keeps working.
from casl.assessment.verification.bisection import CHUNK as CHUNK
from casl.assessment.verification.bisection import HEADING_SPLITS as HEADING_SPLITS
from casl.assessment.verification.bounds import _expand as _expand
from casl.assessment.verification.bounds import _h_range as _h_range
from casl.assessment.verification.bounds import _row_bounds as _row_bounds
from casl.assessment.verification.checks import BYTES_PER_CELL as BYTES_PER_CELL
from casl.assessment.verification.checks import EVIDENCE_TOLERANCE as EVIDENCE_TOLERANCE
from casl.assessment.verification.classify import TRIES as TRIES
from casl.assessment.verification.classify import VIOLATION_ROWS as VIOLATION_ROWS
from casl.assessment.verification.config import CERTIFIED as CERTIFIED
from casl.assessment.verification.config import OUTSIDE as OUTSIDE
from casl.assessment.verification.config import UNKNOWN as UNKNOWN
from casl.assessment.verification.config import VIOLATED as VIOLATED
from casl.assessment.verification.config import Status as Status
from casl.assessment.verification.floor import FAR as FAR
from casl.assessment.verification.floor import FOURTH as FOURTH
from casl.assessment.verification.floor import NEAR as NEAR
from casl.assessment.verification.floor import TILE as TILE
from casl.assessment.verification.floor import _Pack as _Pack
from casl.assessment.verification.floor import _square_range as _square_range
from casl.assessment.verification.rows import _rows as _rows


def verify(
    model: SafetyModel,
    world: World,
    config: VerifyConfig | None = None,
    *,
    dataset: Any = None,
    filter_config: FilterConfig | None = None,
) -> Verification:
    """Verify the assist ``casl.SafetyFilter(model)`` (or with ``filter_config``) on ``world``'s
    floor (module docstring). ``dataset``: the training data, to report all its margins
    (without it, those of the contacts the model file records)."""
    t_start = time.perf_counter()
    cfg = config or VerifyConfig()
    in_c = chosen(cfg.backend)  # compiled cells or numpy's (casl.assessment.verification.backend)
    dyn = _check(model, world)
    check_cell(world, cfg)
    flt = SafetyFilter(model, config=filter_config)
    bp = model.points
    if np.any(bp.anchors[:, 1] != 0) or np.any(bp.anchors[:, 0] < 0):
        raise InvalidConfig("verify needs barrier anchors on the chair's axis, ahead of the axle")
    pts = _Points(bp.anchors[:, 0].copy(), bp.rims.copy(), bp.learned.copy(), bp.rear_flags.copy())
    reach = float(np.max(pts.ahead + np.hypot(*pts.rims.T)))
    n_cells, mb = _memory(world, cfg, reach)
    if mb > cfg.memory_mb:
        raise InvalidConfig(
            f"a {cfg.cell:g} m grid of world {world.name!r} has {n_cells:,} cells and would need "
            f"about {mb:,.0f} MB (limit {cfg.memory_mb:,.0f} MB): use a larger cell"
        )
    a = _Assist(
        flt.alpha,
        flt.level,
        flt.u_min,
        flt.u_max,
        pts,
        _candidates(flt.u_min, flt.u_max),
        _tail(model),
        flt.recovery,
    )
    xmin, xmax, ymin, ymax = world.bounds
    s = cfg.cell
    pad = reach + 2 * s
    with ThreadPoolExecutor(cfg.workers) as pool:
        training = pool.submit(margins, model, dataset)  # independent of the cells: beside them
        floor = _Floor(
            model,
            np.array([xmin - pad, ymin - pad]),
            np.array([xmax + pad, ymax + pad]),
            cfg.floor,
            compiled=in_c,
        )
        a = dataclasses.replace(a, tail=a.tail + 3 * floor.tail)  # the nodes' values are sums too
        flagged = pool.submit(_flagged, world, floor, a, cfg, dyn.radius)  # needs no leaf
        lo, size, status, witness = _bisect(floor, a, cfg, world, pool)
        data_margins = training.result()
        fs_mask, fs_flags = _false_safe(world, cfg, a, flagged.result(), lo, size)
    regions, area = _regions(fs_mask, xmin, ymin, s / 2**cfg.levels)
    return Verification(
        world=world.name,
        lo=lo,
        hi=lo + size,
        status=status,
        false_safe=fs_flags,
        witness=witness,
        false_safe_area=area,
        regions=regions,
        alpha=a.alpha,
        recovery=flt.recovery,
        level=a.level,
        u_min=tuple(a.u_min.tolist()),
        u_max=tuple(a.u_max.tolist()),
        config=cfg,
        seconds=time.perf_counter() - t_start,
        floor_mask=fs_mask,
        origin=(float(xmin), float(ymin)),
        margins=data_margins,
    )


def available_backends() -> tuple[str, ...]:
    """The cells' implementations this installation has: ``("compiled", "python")`` or
    ``("python",)`` (``VerifyConfig(backend=...)``; :mod:`casl.core.backends`)."""
    return _BACKENDS


__all__ = [
    "STATUSES",
    "VERIFICATION_FORMAT",
    "Margins",
    "Region",
    "Verification",
    "VerifyConfig",
    "Worst",
    "available_backends",
    "feasible_rows",
    "margins",
    "verify",
]
