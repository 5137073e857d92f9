"""Verify the learned safety: where the assist can keep its promise, and where ``h`` says safe but
the chair would touch something.

The assist is ``casl.SafetyFilter(model)``: with ``p_k(x)`` the barrier points of the state ``x =
(x, y, heading)``, ``w_k(x, u) = pdot_k`` their velocities and ``S = {x : h(p_k(x)) >= level`` at
every *learned* point ``k}`` (the chair's footprint in the learned safe set), it asks for an input
of the box ``u_min <= u <= u_max`` meeting every row of :meth:`casl.SafetyFilter.barrier_condition`

    g_k(x, u) = grad h(p_k) . w_k(x, u) + alpha (h(p_k) - level) >= 0,

the rim carried ahead always, a rim point of the footprint only while it lies behind the heading and
reversing would lower ``h`` there (``casl.filter``). :func:`verify` covers the world's floor by a
grid of cells ``cell x cell`` over ``(x, y)`` and ``headings`` cells over the heading, and gives
each cell a status:

* ``outside``: no state of the cell is in ``S`` (an upper bound of ``h`` at some learned point,
  over the whole cell, is below ``level``);
* ``certified``: every state of the cell that lies in ``S`` admits a bounded input meeting every
  row. Proved for one input ``u`` of a small candidate set over the whole cell (or over each of
  its two heading halves), with a bound, never a sample. The row is expanded about the cell's
  centre state ``x0`` from the floor node nearest each point ``p_k(x0)`` (:func:`_expand`):
  its value and state gradient there are linear in ``u``, and its state second derivative over
  the cell is bounded through ``M >= ||Hess h||``, ``T >= ||D^3 h||`` and ``G >= |grad h|`` over
  the points' box (:func:`_row_bounds`):

      g_k >= g_k(x0) - |d g_k / dx| s / 2 - |d g_k / dy| s / 2 - |d g_k / dheading| dth / 2
             - ((T |Du| + alpha M) rho^2 + 2 M |Du| r_xy r_th + (3 M l |Du| + G |Du| + alpha
             G l) r_th^2) / 2

  (``Du = (v, l omega)``, ``l`` the point's look-ahead, ``r_xy`` half the cell's diagonal,
  ``r_th = dth / 2``, ``rho = r_xy + l r_th``; the node's Taylor errors added), second order
  in the cell's size; or of first order, ``grad h(p0) . w(theta0) - (M rho + |grad h| r_th) |Du|
  + alpha (min h - level)``; the larger. The candidates bounded are the three best by a screen
  at the top level, inherited by the children (the choice is a guess; the proof is not). Rows of
  learned points need no bound for ``u = 0`` or, on the footprint's rim, for ``v >= 0``: on
  ``S`` their ``h >= level``, and the filter keeps such a row only where ``grad h . heading >
  0``. So a cell whose rim carried ahead has ``min h >= level`` is certified by ``u = 0`` (the
  chair can stop);
* ``violated``: at the cell's centre, in ``S``, no bounded input meets the rows: the rows from
  the nodes' Taylor data, each relaxed by its error bound (a rear row whose use is in doubt
  dropped), are still infeasible by an exact two-input test (some vertex of the polygon ``box &
  {C u >= d}`` meets them all, :func:`feasible_rows`); ``witness`` gives the state. Such a cell
  is not bisected further;
* ``unknown``: neither, down to ``min_cell`` (cells are bisected in ``x``, ``y`` and heading).

**The floor bounds** are in :mod:`casl.verification.floor`.

**False-safe**: a cell is flagged when some state of it might have ``h >= level`` at every learned
point (it is not ``outside``) while the footprint (the disc of the chair's ``radius``) overlaps an
obstacle or leaves the floor (``World.clearance`` minus the cell's half-diagonal is below the
radius: the clearance is 1-Lipschitz). Flags are refined by bisection to ``min_cell`` too; a flag
may be a false alarm, never a miss. The false-safe area is the floor area of the flagged cells.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from casl.dynamics import Unicycle
from casl.errors import InvalidConfig
from casl.filter import FilterConfig, SafetyFilter
from casl.kernel import Array
from casl.model import SafetyModel
from casl.verification.assist import _Assist as _Assist
from casl.verification.assist import _candidates as _candidates
from casl.verification.assist import _learned as _learned
from casl.verification.assist import _Points as _Points
from casl.verification.assist import _tail as _tail
from casl.verification.bounds import _at_nodes as _at_nodes
from casl.verification.bounds import _Cells as _Cells
from casl.verification.bounds import _expand as _expand
from casl.verification.bounds import _h_bounds as _h_bounds
from casl.verification.bounds import _h_range as _h_range
from casl.verification.bounds import _penalties as _penalties
from casl.verification.bounds import _row_bounds as _row_bounds
from casl.verification.bounds import _screen as _screen
from casl.verification.bounds import _take as _take
from casl.verification.classify import TRIES as TRIES
from casl.verification.classify import VIOLATION_ROWS as VIOLATION_ROWS
from casl.verification.classify import _classify as _classify
from casl.verification.classify import _decide as _decide
from casl.verification.classify import _violated as _violated
from casl.verification.config import CERTIFIED as CERTIFIED
from casl.verification.config import OUTSIDE as OUTSIDE
from casl.verification.config import STATUSES as STATUSES
from casl.verification.config import UNKNOWN as UNKNOWN
from casl.verification.config import VERIFICATION_FORMAT as VERIFICATION_FORMAT
from casl.verification.config import VIOLATED as VIOLATED
from casl.verification.config import Status as Status
from casl.verification.config import VerifyConfig as VerifyConfig
from casl.verification.floor import _GX as _GX
from casl.verification.floor import _GY as _GY
from casl.verification.floor import _H as _H
from casl.verification.floor import _HESS as _HESS
from casl.verification.floor import _HXX as _HXX
from casl.verification.floor import _HXY as _HXY
from casl.verification.floor import _HYY as _HYY
from casl.verification.floor import _M as _M
from casl.verification.floor import _T as _T
from casl.verification.floor import _TERMS as _TERMS
from casl.verification.floor import _THIRD as _THIRD
from casl.verification.floor import FAR as FAR
from casl.verification.floor import FOURTH as FOURTH
from casl.verification.floor import NEAR as NEAR
from casl.verification.floor import TILE as TILE
from casl.verification.floor import _factors as _factors
from casl.verification.floor import _Floor as _Floor
from casl.verification.floor import _Pack as _Pack
from casl.verification.floor import _running as _running
from casl.verification.floor import _square_range as _square_range
from casl.verification.floor import _tail_of as _tail_of
from casl.verification.grid import _angle_range as _angle_range
from casl.verification.grid import _split as _split
from casl.verification.margins import Margins as Margins
from casl.verification.margins import Worst as Worst
from casl.verification.margins import margins as margins
from casl.verification.result import Region as Region
from casl.verification.result import Verification as Verification
from casl.verification.rows import _rows as _rows
from casl.verification.rows import feasible_rows as feasible_rows
from casl.world import World

HEADING_SPLITS = 1  # a cell left unknown above min_cell is tried as two heading halves first
CHUNK = 2048  # cells evaluated together (bounds the working memory)
BYTES_PER_CELL = 2000  # >= the peak working memory per top-level cell (measured 500-900 bytes)
EVIDENCE_TOLERANCE = (
    0.1  # [m] a contact this far (plus the look-ahead) from every surface: another world
)


def _check(model: SafetyModel, world: World) -> Unicycle:
    """The model must be the wheelchair's and have been learned in this world."""
    dyn = model.dynamics_model()
    if not isinstance(dyn, Unicycle):
        raise InvalidConfig(
            f"the worlds are driven by the wheelchair (unicycle dynamics); this model was learned "
            f"for {model.dynamics!r}"
        )
    xmin, xmax, ymin, ymax = world.bounds
    c = model.centers
    if not (
        c[:, 0].max() >= xmin
        and c[:, 0].min() <= xmax
        and c[:, 1].max() >= ymin
        and c[:, 1].min() <= ymax
    ):
        raise InvalidConfig(
            f"the model's h lives on x {c[:, 0].min():.2f}..{c[:, 0].max():.2f}, y "
            f"{c[:, 1].min():.2f}..{c[:, 1].max():.2f}, off world {world.name!r}'s floor "
            f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}]"
        )
    for failure in (model.info.get("evidence") or {}).get("failures", []):
        contact = np.asarray(failure.get("contact", []), float).reshape(-1)
        if contact.shape != (2,):
            continue
        gap = float(world.clearance(contact[None])[0])
        if abs(gap) > EVIDENCE_TOLERANCE + float(np.max(model.points.anchors[:, 0])):
            raise InvalidConfig(
                f"the model's failed run {failure.get('id')!r} touched something at "
                f"({contact[0]:.2f}, {contact[1]:.2f}), {gap:.2f} m from every surface of world "
                f"{world.name!r}: it was learned in another world"
            )
    return dyn


def _memory(world: World, cfg: VerifyConfig, reach: float) -> tuple[int, float]:
    xmin, xmax, ymin, ymax = world.bounds
    top = math.ceil((xmax - xmin) / cfg.cell) * math.ceil((ymax - ymin) / cfg.cell)
    f = cfg.floor
    floor = ((xmax - xmin + 2 * reach) / f + 2) * ((ymax - ymin + 2 * reach) / f + 2)
    return top * cfg.headings, (top * cfg.headings * BYTES_PER_CELL + floor * 400) / 1e6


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
    dyn = _check(model, world)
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
    )
    xmin, xmax, ymin, ymax = world.bounds
    s = cfg.cell
    pad = reach + 2 * s
    floor = _Floor(
        model, np.array([xmin - pad, ymin - pad]), np.array([xmax + pad, ymax + pad]), cfg.floor
    )
    a = dataclasses.replace(a, tail=a.tail + 3 * floor.tail)  # the nodes' values are sums too
    nx, ny, nt = math.ceil((xmax - xmin) / s), math.ceil((ymax - ymin) / s), cfg.headings
    dth = 2 * np.pi / nt
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    xy = np.column_stack([xmin + s * gi.ravel(), ymin + s * gj.ravel()])
    learned = _learned(pts)
    if not np.any(learned.ahead):  # S has no heading: find the cells outside it once
        flat = np.column_stack([xy, np.full(len(xy), -np.pi)])
        hhi = _square_range(floor, learned, flat, s, 2 * np.pi)
        out2d = (hhi < a.level).any(axis=1)
    else:
        out2d = np.zeros(len(xy), bool)

    leaves_lo: list[Array] = []
    leaves_level: list[NDArray[np.int64]] = []
    leaves_status: list[NDArray[np.int8]] = []
    leaves_witness: list[Array] = []
    outside = np.column_stack(
        [np.repeat(xy[out2d], nt, axis=0), np.tile(-np.pi + dth * np.arange(nt), int(out2d.sum()))]
    )
    leaves_lo.append(outside)
    leaves_status.append(np.full(len(outside), OUTSIDE, np.int8))
    leaves_level.append(np.zeros(len(outside), np.int64))
    leaves_witness.append(np.full((len(outside), 3), np.nan))
    inside = xy[~out2d]
    todo = np.column_stack(
        [np.repeat(inside, nt, axis=0), np.tile(-np.pi + dth * np.arange(nt), len(inside))]
    )
    side, width = s, dth
    base = None
    best: NDArray[np.int64] | None = None
    # The squares' bounds of h over the top cells' boxes, one heading sector at a time; the
    # children's boxes lie in their parent's, so they inherit them.
    hsq = np.empty((len(todo), len(pts.ahead)))
    for t in range(nt):
        hsq[t::nt] = _square_range(floor, pts, todo[t::nt], s, dth)
    for level in range(cfg.levels + 1):
        if not len(todo):
            break
        reach_l = (floor.f + side) / math.sqrt(2) + float(pts.ahead.max()) * width / 2
        pack = _Pack(floor, reach_l, base)
        base = pack.fields
        st = np.full(len(todo), UNKNOWN, np.int8)
        witness = np.full((len(todo), 3), np.nan)
        chosen = np.zeros((len(todo), TRIES), np.int64)
        for part in _chunks(len(todo), CHUNK):
            st[part], witness[part], chosen[part], hsq[part] = _decide(
                pack,
                a,
                todo[part],
                side,
                width,
                None if best is None else best[part],
                HEADING_SPLITS if level < cfg.levels else 0,
                hsq[part],
            )
        last = level == cfg.levels
        done = st != UNKNOWN if not last else np.ones(len(todo), bool)
        leaves_lo.append(todo[done])
        leaves_status.append(st[done])
        leaves_level.append(np.full(int(done.sum()), level, np.int64))
        leaves_witness.append(witness[done])
        if last:
            break
        todo = _split(todo[~done], side, width)
        best = np.repeat(chosen[~done], 8, axis=0)
        hsq = np.repeat(hsq[~done], 8, axis=0)
        side, width = side / 2, width / 2

    lo = np.concatenate(leaves_lo)
    lev = np.concatenate(leaves_level)
    size = np.column_stack([s / 2.0**lev, s / 2.0**lev, dth / 2.0**lev])
    fs_mask, fs_flags = _false_safe(model, world, floor, a, cfg, dyn.radius, lo, size)
    regions, area = _regions(fs_mask, xmin, ymin, s / 2**cfg.levels)
    return Verification(
        world=world.name,
        lo=lo,
        hi=lo + size,
        status=np.concatenate(leaves_status),
        false_safe=fs_flags,
        witness=np.concatenate(leaves_witness),
        false_safe_area=area,
        regions=regions,
        alpha=a.alpha,
        level=a.level,
        u_min=tuple(a.u_min.tolist()),
        u_max=tuple(a.u_max.tolist()),
        config=cfg,
        seconds=time.perf_counter() - t_start,
        floor_mask=fs_mask,
        origin=(float(xmin), float(ymin)),
        margins=margins(model, dataset),
    )


def _chunks(n: int, size: int) -> list[slice]:
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _false_safe(
    model: SafetyModel,
    world: World,
    floor: _Floor,
    a: _Assist,
    cfg: VerifyConfig,
    radius: float,
    lo: Array,
    size: Array,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The false-safe floor on the finest grid ``(nx 2^L, ny 2^L)``, and each leaf's flag.

    A cell may be false-safe when it is not provably outside and the footprint's clearance may be
    below the radius somewhere in it. Bisected to ``min_cell``; with learned points that turn with
    the heading (a look-ahead point) over the headings too."""
    xmin, xmax, ymin, ymax = world.bounds
    s, levels, nt = cfg.cell, cfg.levels, cfg.headings
    learned = _learned(a.pts)
    turning = bool(np.any(learned.ahead != 0))
    nth = nt if turning else 1
    dth = 2 * np.pi / nth
    nx, ny = math.ceil((xmax - xmin) / s), math.ceil((ymax - ymin) / s)
    fine = 2**levels
    mask = np.zeros((nx * fine, ny * fine, nth * fine if turning else 1), bool)
    gi, gj, gt = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nth), indexing="ij")
    todo = np.column_stack(
        [xmin + s * gi.ravel(), ymin + s * gj.ravel(), -np.pi + dth * gt.ravel()]
    )
    side, width = s, dth
    for level in range(levels + 1):
        if not len(todo):
            break
        if turning:  # the boxes turn with each cell's heading: one sector at a time
            hhi = np.empty((len(todo), len(learned.ahead)))
            sector = np.floor((todo[:, 2] + np.pi) / width + 0.5).astype(np.int64)
            order = np.argsort(sector, kind="stable")
            cuts = np.flatnonzero(np.diff(sector[order])) + 1
            for group in np.split(order, cuts):
                hhi[group] = _square_range(floor, learned, todo[group], side, width)
        else:
            hhi = _square_range(floor, learned, todo, side, width)
        maybe_in = (hhi >= a.level).all(axis=1)
        centre = todo[:, :2] + side / 2
        near = world.clearance(centre) - side / math.sqrt(2) < radius
        flagged = todo[maybe_in & near]
        if level == levels:
            step = s / fine
            i = np.floor((flagged[:, 0] - xmin) / step + 0.5).astype(np.int64)
            j = np.floor((flagged[:, 1] - ymin) / step + 0.5).astype(np.int64)
            k = (
                np.floor((flagged[:, 2] + np.pi) / width + 0.5).astype(np.int64)
                if turning
                else np.zeros(len(i), np.int64)
            )
            mask[i, j, k] = True
            break
        todo = _split(flagged, side, width)
        if not turning:
            todo = todo[::2]  # no heading to bisect
        side, width = side / 2, width / 2
    # Each leaf (aligned on its level's grid): any flagged fine cell within it, read off the
    # mask reduced by blocks of the leaf's size.
    flags = np.zeros(len(lo), bool)
    step = s / fine
    block = np.round(size[:, 0] / step).astype(np.int64)
    for n in np.unique(block).tolist():
        sel = block == n
        nk = n if turning else 1
        reduced: NDArray[np.bool_] = np.asarray(
            mask.reshape(mask.shape[0] // n, n, mask.shape[1] // n, n, mask.shape[2] // nk, nk).any(
                axis=(1, 3, 5)
            )
        )
        i = np.floor((lo[sel, 0] - xmin) / (n * step) + 0.5).astype(np.int64)
        j = np.floor((lo[sel, 1] - ymin) / (n * step) + 0.5).astype(np.int64)
        k = (
            np.floor((lo[sel, 2] + np.pi) / (nk * dth / fine) + 0.5).astype(np.int64)
            % reduced.shape[2]
            if turning
            else np.zeros(int(sel.sum()), np.int64)
        )
        flags[sel] = reduced[i, j, k]
    return np.asarray(mask.any(axis=2)), flags


def _regions(
    mask: NDArray[np.bool_], xmin: float, ymin: float, step: float
) -> tuple[tuple[Region, ...], float]:
    """Connected false-safe regions, largest first, and their total area."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return (), 0.0
    found = ndimage.find_objects(labels)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    regions = [
        Region(
            (xmin + sl[0].start * step, ymin + sl[1].start * step),
            (xmin + sl[0].stop * step, ymin + sl[1].stop * step),
            float(sizes[i] * step * step),
        )
        for i, sl in enumerate(found)
    ]
    regions.sort(key=lambda r: -r.area)
    return tuple(regions), float(mask.sum() * step * step)


__all__ = [
    "STATUSES",
    "VERIFICATION_FORMAT",
    "Margins",
    "Region",
    "Verification",
    "VerifyConfig",
    "Worst",
    "feasible_rows",
    "margins",
    "verify",
]
