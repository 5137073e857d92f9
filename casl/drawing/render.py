"""What the app draws of a safety model, computed with numpy and contourpy (no viser, no
matplotlib).

* :func:`floor_grid` and :func:`evaluate_grid`: ``h`` on a regular grid over a floor
  ``bounds = (xmin, xmax, ymin, ymax)`` [m]; ``H[i, j] = h(xs[j], ys[i])`` (row ``i`` is ``y``);
  :func:`rbf_grid` does the same for an RBF model in one matrix product.
* :func:`colorize`: ``H`` as an RGB ``uint8`` image, unsafe (``h < 0``) in reds, safe in teals,
  white at ``h = 0``; row 0 of the image is the *largest* ``y``, so the image reads like the floor
  seen from above with ``+y`` up.
* :func:`contour_segments`: the level set ``{h = level}`` as line segments ``(k, 2, 2)`` by
  contourpy's marching squares (linear interpolation along cell edges; saddles resolved by the
  cell's mean).
* :func:`user_levels`: which level sets of ``h`` stand for the user's own safety levels: the
  rewards of their successful runs (the learner asks ``h >= reward`` along each run), with the
  "too close for me" boundary (the lowest reward of a run labelled ``safe`` when some are
  ``semisafe``) picked out.
* :func:`reward_colors`, :func:`polyline_segments`, :func:`decimate`: runs as coloured lines.
* :func:`explored_mask`, :func:`shade_unexplored`: where no sample of any run has been within
  ``UNEXPLORED_SIGMAS`` sigma, drawn hatched grey rather than in the colours of learned ``h``.

``h`` is evaluated on the points given: for the wheelchair that is the barrier (look-ahead)
point, so the map shows where the point ahead of the axle may go.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
from contourpy import LineType, contour_generator
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from casl.core.errors import InvalidConfig

Array = NDArray[np.float64]
Image = NDArray[np.uint8]

UNSAFE_LIGHT = (252, 228, 222)
UNSAFE_DARK = (196, 42, 38)
ZERO_WHITE = (250, 250, 246)
SAFE_DARK = (34, 130, 118)
FAILURE_COLOR = (25, 25, 25)
_REWARD_RAMP = ((236, 132, 24), (150, 62, 176), (32, 92, 224))  # low -> high reward


def floor_grid(
    bounds: Sequence[float], resolution: float, *, max_cells: int = 250_000
) -> tuple[Array, Array]:
    """Cell-centre coordinates ``(xs (nx,), ys (ny,))`` covering ``bounds`` every ``resolution`` m.

    The step grows if the grid would exceed ``max_cells`` cells, so a large floor stays cheap.
    """
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    if not (xmin < xmax and ymin < ymax):
        raise InvalidConfig(
            "bounds must be (xmin, xmax, ymin, ymax) with xmin < xmax and ymin < ymax"
        )
    if not resolution > 0:
        raise InvalidConfig(f"resolution must be positive, got {resolution}")
    width, depth = xmax - xmin, ymax - ymin
    step = max(float(resolution), float(np.sqrt(width * depth / max_cells)))
    nx = max(2, int(np.ceil(width / step)))
    ny = max(2, int(np.ceil(depth / step)))
    xs = xmin + (np.arange(nx, dtype=np.float64) + 0.5) * (width / nx)
    ys = ymin + (np.arange(ny, dtype=np.float64) + 0.5) * (depth / ny)
    return xs, ys


def evaluate_grid(
    h: Callable[[Array], ArrayLike], xs: ArrayLike, ys: ArrayLike, *, chunk: int = 8192
) -> Array:
    """``H (ny, nx)`` with ``H[i, j] = h([[xs[j], ys[i]]])``; ``h`` maps ``(k, 2)`` points to
    ``(k,)`` and is called on chunks of at most ``chunk`` points."""
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    out = np.empty(len(points))
    for start in range(0, len(points), chunk):
        part = points[start : start + chunk]
        out[start : start + chunk] = np.asarray(h(part), dtype=float).reshape(len(part))
    return out.reshape(len(ys), len(xs))


def rbf_grid(
    centers: ArrayLike,
    theta: ArrayLike,
    sigma: float | ArrayLike,
    bias: float,
    xs: ArrayLike,
    ys: ArrayLike,
) -> Array:
    """:func:`evaluate_grid` of the RBF model ``h(p) = sum_c theta_c exp(-|p - c|^2 / (2 sigma^2))
    + bias`` (:class:`casl.SafetyModel`), exactly and fast: the Gaussian separates in ``x`` and
    ``y``, so ``H = (E_y * theta) E_x' + bias`` with ``E_x[j, c] = exp(-(xs_j - c_x)^2 / (2
    sigma^2))``: one matrix product instead of a kernel row per grid point. Centres of one width
    on a lattice (a fit's are) share their few distinct ``x`` and ``y``: then ``H = E_y Theta
    E_x'`` over those, ``Theta`` the weights placed on the lattice's nodes, 30x fewer products
    (:func:`rbf_grid_direct` is the one product over every centre)."""
    c, t, widths, xs, ys = _grid_args(centers, theta, sigma, xs, ys)
    H = np.full((len(ys), len(xs)), float(bias))
    for width in np.unique(widths):
        same = widths == width
        H += _lattice_sum(c[same], t[same], float(width), xs, ys)
    return H


def rbf_grid_direct(
    centers: ArrayLike,
    theta: ArrayLike,
    sigma: float | ArrayLike,
    bias: float,
    xs: ArrayLike,
    ys: ArrayLike,
) -> Array:
    """:func:`rbf_grid` as one product over every centre: the reference it is held to."""
    c, t, widths, xs, ys = _grid_args(centers, theta, sigma, xs, ys)
    k = -0.5 / widths**2
    ex = np.exp(k * (xs[:, None] - c[None, :, 0]) ** 2)  # (nx, c)
    ey = np.exp(k * (ys[:, None] - c[None, :, 1]) ** 2)  # (ny, c)
    return (ey * t) @ ex.T + float(bias)


def _grid_args(
    centers: ArrayLike, theta: ArrayLike, sigma: float | ArrayLike, xs: ArrayLike, ys: ArrayLike
) -> tuple[Array, Array, Array, Array, Array]:
    c = np.asarray(centers, dtype=float)
    if c.size and (c.ndim != 2 or c.shape[1] != 2):
        raise InvalidConfig(f"the floor's drawing is planar: centres (c, 2), got shape {c.shape}")
    c = c.reshape(-1, 2)
    t = np.asarray(theta, dtype=float).reshape(-1)
    widths = np.broadcast_to(np.asarray(sigma, dtype=float), t.shape)  # one, or one per centre
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    return c, t, widths, xs, ys


def _lattice_sum(c: Array, t: Array, width: float, xs: Array, ys: Array) -> Array:
    """``sum_c theta_c exp(-|p - c|^2 / (2 width^2))`` on the grid, for centres of one width."""
    k = -0.5 / width**2
    ux, ix = np.unique(c[:, 0], return_inverse=True)
    uy, iy = np.unique(c[:, 1], return_inverse=True)
    ex = np.exp(k * (xs[:, None] - ux[None, :]) ** 2)  # (nx, distinct x)
    ey = np.exp(k * (ys[:, None] - uy[None, :]) ** 2)  # (ny, distinct y)
    if len(ux) * len(uy) <= 4 * len(t):  # a lattice (or near one): weights on its nodes
        nodes = np.zeros((len(uy), len(ux)))
        np.add.at(nodes, (iy.reshape(-1), ix.reshape(-1)), t)
        return (ey @ nodes) @ ex.T
    return (ey[:, iy.reshape(-1)] * t) @ ex[:, ix.reshape(-1)].T


def _ramp(t: Array, start: Sequence[int], end: Sequence[int]) -> Array:
    a = np.asarray(start, dtype=float)
    b = np.asarray(end, dtype=float)
    return a + (b - a) * t[..., None]


def colorize(
    H: ArrayLike, *, unsafe_scale: float | None = None, safe_scale: float | None = None
) -> Image:
    """``H (ny, nx)`` as an RGB image ``(ny, nx, 3)`` ``uint8``, row 0 = largest ``y``.

    ``h < 0`` goes from light to dark red as ``-h`` reaches ``unsafe_scale``, ``h >= 0`` from white
    to teal as ``h`` reaches ``safe_scale``; a scale of None is the 95th percentile of ``|h|`` on
    that side (so one outlier does not wash the map out). Non-finite values are drawn grey.
    """
    H = np.asarray(H, dtype=float)
    if H.ndim != 2:
        raise InvalidConfig(f"H must be 2-D (ny, nx), got shape {H.shape}")
    finite = np.isfinite(H)
    values = np.where(finite, H, 0.0)

    def scale(side: Array, given: float | None) -> float:
        if given is not None:
            if not given > 0:
                raise InvalidConfig(f"a colour scale must be positive, got {given}")
            return float(given)
        return float(np.percentile(side, 95)) if side.size else 1.0

    neg = scale(-values[finite & (values < 0)], unsafe_scale) or 1.0
    pos = scale(values[finite & (values >= 0)], safe_scale) or 1.0
    t_neg = np.clip(-values / neg, 0.0, 1.0)
    t_pos = np.clip(values / pos, 0.0, 1.0)
    unsafe = _ramp(t_neg, UNSAFE_LIGHT, UNSAFE_DARK)
    safe = _ramp(t_pos, ZERO_WHITE, SAFE_DARK)
    rgb = np.where((values < 0)[..., None], unsafe, safe)
    rgb[~finite] = 128.0
    return np.ascontiguousarray(np.round(rgb[::-1]).astype(np.uint8))


def contour_segments(H: ArrayLike, xs: ArrayLike, ys: ArrayLike, level: float = 0.0) -> Array:
    """Line segments ``(k, 2, 2)`` [m] of ``{h = level}`` on the grid ``H[i, j] = h(xs[j], ys[i])``.

    Marching squares by :mod:`contourpy` (its ``serial`` algorithm, matplotlib's): a corner is
    *above* when ``h >= level``; crossings placed by linear interpolation along cell edges, a
    saddle cell split by the value at its centre (the mean of its corners); non-finite values
    are left out. Each polyline is returned
    as its consecutive segments, in no particular order.
    """
    H = np.asarray(H, dtype=float)
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    if H.shape != (len(ys), len(xs)):
        raise InvalidConfig(
            f"H has shape {H.shape}, expected (len(ys), len(xs)) = {(len(ys), len(xs))}"
        )
    if H.shape[0] < 2 or H.shape[1] < 2:
        return np.zeros((0, 2, 2))
    generator = contour_generator(
        x=xs, y=ys, z=np.ma.masked_invalid(H), name="serial", line_type=LineType.Separate
    )
    # contourpy counts a corner as above when h > level; one ulp lower makes it h >= level.
    lines = cast("list[Array]", generator.lines(float(np.nextafter(float(level), -np.inf))))
    segments = [np.stack([line[:-1], line[1:]], axis=1) for line in lines if len(line) >= 2]
    if not segments:
        return np.zeros((0, 2, 2))
    return np.concatenate(segments).astype(np.float64, copy=False)


@dataclass(frozen=True)
class SafetyLevels:
    """Level sets of ``h`` that carry the user's meaning (see :func:`user_levels`)."""

    comfort: float | None  # the "too close for me" boundary, or None if the user set none
    levels: tuple[float, ...]  # other reward levels of successful runs, ascending


def user_levels(
    labels: Sequence[str], rewards: Sequence[float], *, max_levels: int = 4
) -> SafetyLevels:
    """The user's safety levels from their runs' labels and rewards.

    The learner asks ``h >= reward`` along every successful run, so each successful run's reward is
    a level of ``h`` the user vouched for. ``comfort`` is the lowest reward of a ``safe`` run when
    the user marked some runs ``semisafe`` (too close for them); ``levels`` are up to
    ``max_levels`` of the other distinct positive rewards, spread over their range.
    """
    if len(labels) != len(rewards):
        raise InvalidConfig(f"{len(labels)} labels for {len(rewards)} rewards")
    safe = [float(r) for lab, r in zip(labels, rewards, strict=True) if lab == "safe"]
    semisafe = [float(r) for lab, r in zip(labels, rewards, strict=True) if lab == "semisafe"]
    comfort = min(safe) if safe and semisafe else None
    distinct = sorted({round(r, 9) for r in safe + semisafe if r > 0 and r != comfort})
    if len(distinct) > max_levels > 0:
        picks = np.linspace(0, len(distinct) - 1, max_levels).round().astype(int)
        distinct = [distinct[i] for i in sorted(set(picks.tolist()))]
    elif max_levels <= 0:
        distinct = []
    return SafetyLevels(comfort=comfort, levels=tuple(distinct))


def reward_colors(
    rewards: ArrayLike, *, low: float | None = None, high: float | None = None
) -> Image:
    """RGB ``uint8`` colours ``(n, 3)`` of runs by reward: failures (``< 0``) near black, successes
    along orange -> purple -> blue from ``low`` to ``high`` (default: their own range)."""
    r = np.asarray(rewards, dtype=float).reshape(-1)
    ok = r >= 0
    lo = float(np.min(r[ok])) if low is None and np.any(ok) else (low if low is not None else 0.0)
    hi = (
        float(np.max(r[ok])) if high is None and np.any(ok) else (high if high is not None else 1.0)
    )
    t = np.clip((r - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.full(r.shape, 1.0)
    ramp = np.asarray(_REWARD_RAMP, dtype=float)
    scaled = t * (len(ramp) - 1)
    k = np.minimum(scaled.astype(int), len(ramp) - 2)
    frac = (scaled - k)[:, None]
    rgb = ramp[k] + (ramp[k + 1] - ramp[k]) * frac
    rgb[~ok] = FAILURE_COLOR
    return np.round(rgb).astype(np.uint8)


def decimate(points: ArrayLike, min_step: float) -> Array:
    """The polyline ``(k, d)`` with one point per ``min_step`` of path length (the first point of
    each stretch; the last point always kept): fewer segments to send, the same shape on screen.
    Vectorised (cumulative arc length), so it is cheap enough for a 50 Hz loop."""
    p = np.asarray(points, dtype=float)
    if len(p) <= 2 or min_step <= 0:
        return p.copy()
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])
    bucket = np.floor(arc / min_step)
    keep = np.flatnonzero(np.diff(bucket, prepend=-1.0) > 0)
    if keep[-1] != len(p) - 1:
        keep = np.append(keep, len(p) - 1)
    return p[keep]


class Decimator:
    """:func:`decimate` of a polyline that only grows (a run being driven, read five times a
    second): each :meth:`update` reads only the points added since the last one, and gives the
    same points as ``decimate(points, min_step)`` (the arc length is summed in the same order).
    A polyline that is not the last one extended (shorter, or another first or last-read point)
    starts over."""

    def __init__(self, min_step: float):
        self.min_step = float(min_step)
        self._reset()

    def _reset(self) -> None:
        self._n = 0  # points read
        self._first: Array | None = None
        self._last: Array | None = None
        self._arc = 0.0  # arc length at the last point read
        self._bucket = -1.0
        self._kept: list[Array] = []  # the first point of each stretch, in chunks
        self._kept_last = -1  # the index of the last of them

    def update(self, points: ArrayLike) -> Array:
        """The decimated polyline of ``points (k, d)``, which extends the last one given."""
        p = np.asarray(points, dtype=float)
        if (
            len(p) < self._n
            or (self._n and not np.array_equal(p[0], self._first))
            or (self._n and not np.array_equal(p[self._n - 1], self._last))
            or len(p) <= 2
            or self.min_step <= 0
        ):
            self._reset()
        if len(p) <= 2 or self.min_step <= 0:
            return p.copy()
        if self._n == 0:
            self._first = p[0].copy()
            steps = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
            arc = np.concatenate([[0.0], np.cumsum(steps)])
            new = p
        else:
            assert self._last is not None
            new = p[self._n :]
            steps = np.linalg.norm(
                np.diff(np.vstack([self._last[None], new])[:, :2], axis=0), axis=1
            )
            arc = np.cumsum(np.concatenate([[self._arc], steps]))[1:]
        if len(new):
            bucket = np.floor(arc / self.min_step)
            starts = np.flatnonzero(np.diff(bucket, prepend=self._bucket) > 0)
            if len(starts):
                self._kept.append(new[starts].copy())
                self._kept_last = self._n + int(starts[-1])
            self._bucket = float(bucket[-1])
            self._arc = float(arc[-1])
            self._last = new[-1].copy()
            self._n = len(p)
        kept = np.concatenate(self._kept) if self._kept else p[:0]
        if len(self._kept) > 1:
            self._kept = [kept]
        if self._kept_last != len(p) - 1:
            kept = np.vstack([kept, p[-1:]])
        return kept


def polyline_segments(points: ArrayLike, z: float = 0.0) -> NDArray[np.float32]:
    """A polyline ``(k, 2)`` as segments ``(k - 1, 2, 3)`` at height ``z`` (viser's line format)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    xyz = np.column_stack([p, np.full(len(p), float(z))])
    return np.stack([xyz[:-1], xyz[1:]], axis=1).astype(np.float32)


UNEXPLORED_SIGMAS = (
    2.0  # a floor point farther than this many sigma from every sample is unexplored
)
UNEXPLORED_GREY = (178, 178, 174)


def explored_mask(
    xs: ArrayLike, ys: ArrayLike, points: ArrayLike, radius: float
) -> NDArray[np.bool_]:
    """``E (ny, nx)``: True where the grid point ``(xs[j], ys[i])`` lies within ``radius`` [m] of at
    least one of ``points (k, 2)`` (the samples the model was fitted to). Elsewhere no run
    has been near, and ``h`` there is the model's guess for empty space, not something learned:
    with an RBF model of width ``sigma``, ``radius = UNEXPLORED_SIGMAS * sigma`` is where a
    sample's kernel has fallen below ``exp(-2) = 0.14``. Exact: each grid point's nearest sample
    (a k-d tree) is held to ``dx^2 + dy^2 <= radius^2``, as :func:`explored_mask_rows` holds
    every sample a row at a time, in about 2/5 of its time (cluttered's floor: 18 ms for 40)."""
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    p = _thinned(np.asarray(points, dtype=float).reshape(-1, 2), radius)
    mask = np.zeros((len(ys), len(xs)), dtype=bool)
    if len(p) == 0 or not radius > 0:
        return mask
    gx, gy = np.meshgrid(xs, ys)
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    distance, nearest = cKDTree(p).query(grid, distance_upper_bound=float(radius) * (1 + 1e-9))
    near = np.flatnonzero(np.isfinite(distance))
    q = p[nearest[near]]
    # the row loop's test, on the nearest sample (the same sums: the same verdicts, but for a
    # second sample at the disc's edge within rounding of the nearest's distance)
    within = (grid[near, 0] - q[:, 0]) ** 2 + (q[:, 1] - grid[near, 1]) ** 2 <= float(radius) ** 2
    mask.reshape(-1)[near[within]] = True
    return mask


def explored_mask_rows(
    xs: ArrayLike, ys: ArrayLike, points: ArrayLike, radius: float
) -> NDArray[np.bool_]:
    """:func:`explored_mask` one grid row at a time over every thinned sample: the reference its
    tests hold it to (``O(k * nx * ny)``)."""
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    p = _thinned(np.asarray(points, dtype=float).reshape(-1, 2), radius)
    mask = np.zeros((len(ys), len(xs)), dtype=bool)
    if len(p) == 0 or not radius > 0:
        return mask
    r2 = float(radius) ** 2
    dx2 = (xs[None, :] - p[:, 0, None]) ** 2  # (k, nx)
    for i, y in enumerate(ys):
        near = (p[:, 1] - y) ** 2 <= r2
        if np.any(near):
            mask[i] = np.any(dx2[near] + (p[near, 1, None] - y) ** 2 <= r2, axis=0)
    return mask


def _thinned(p: Array, radius: float) -> Array:
    """The first of ``p (k, 2)`` in each cell of side ``radius / 4`` (in order): the mask changes
    by at most ``radius / 4`` at its edge. The cells are numbered as integers (``np.unique`` on
    rows sorts row views, several times slower)."""
    if len(p) == 0 or not radius > 0:
        return p
    cell = np.floor(p / (float(radius) / 4.0)).astype(np.int64)
    cell -= cell.min(axis=0)
    code = cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1]
    _, keep = np.unique(code, return_index=True)
    return p[np.sort(keep)]


def shade_unexplored(image: ArrayLike, explored: ArrayLike, *, stripe: int = 6) -> Image:
    """``image`` (as from :func:`colorize`, row 0 = largest ``y``) with every unexplored cell
    (``explored[i, j]`` False, row 0 = smallest ``y`` like ``H``) drawn as grey diagonal hatching
    over a faded copy of its colour: "nobody has driven here" instead of "learned unsafe"."""
    img = np.asarray(image, dtype=float)
    out = img.copy()
    unexplored = ~np.asarray(explored, dtype=bool)[::-1]
    if img.shape[:2] != unexplored.shape:
        raise ValueError(f"image {img.shape[:2]} and mask {unexplored.shape} differ in shape")
    ii, jj = np.indices(unexplored.shape)
    hatch = ((ii + jj) % stripe) < max(1, stripe // 3)
    faded = 0.35 * img + 0.65 * np.asarray(UNEXPLORED_GREY, dtype=float)
    out[unexplored] = faded[unexplored]
    out[unexplored & hatch] = (120.0, 120.0, 116.0)
    return np.ascontiguousarray(np.round(out).astype(np.uint8))


def lift(segments: ArrayLike, z: float = 0.0) -> NDArray[np.float32]:
    """Planar segments ``(k, 2, 2)`` as ``(k, 2, 3)`` at height ``z``."""
    s = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    return np.concatenate([s, np.full((*s.shape[:2], 1), float(z))], axis=-1).astype(np.float32)


__all__ = [
    "SafetyLevels",
    "colorize",
    "contour_segments",
    "decimate",
    "evaluate_grid",
    "explored_mask",
    "explored_mask_rows",
    "floor_grid",
    "lift",
    "polyline_segments",
    "rbf_grid",
    "rbf_grid_direct",
    "reward_colors",
    "shade_unexplored",
    "user_levels",
]
