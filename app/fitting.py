"""Refitting h in the background: a debounced queue, one worker thread, one solver process.

Every new run or ranking change asks for a refit of one (profile, world). A request for a key
that has been quiet for ``debounce`` seconds starts at once (the user who rates one run sees the
new map without waiting out a debounce); while it fits, or within ``debounce`` of the last request,
:class:`FitService` waits ``debounce`` seconds for more requests of the same key (the rest of a
burst of rating clicks becomes one more fit, on the last data), never longer than ``max_delay``
after the first of them. The worker thread then reads the
dataset from storage (``load``), runs :func:`compute` (the fit and everything drawn of it) in a
separate process, and hands the outcome to ``on_done``. Nothing runs on viser's callback pool,
and the solver's Python work does not compete for the GIL with the 50 Hz driving loop.

A fit that fails (solver error, bad data, a crashed process) is reported as a :class:`FitOutcome`
with ``error`` set; the caller keeps the previous model. A request for a key that is fitting right
now runs again after it, on the newest data.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Hashable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from app.pools import fit_process, stop_pool
from casl.active.suggest import SUGGEST_MEASURE, Suggestion, suggest
from casl.active.uncertainty import uncertainty_of
from casl.core.errors import CaslError, InvalidConfig
from casl.core.margin_model import MarginModel
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.data.world import World, list_worlds
from casl.drawing import render
from casl.learner import CreditAssignment, FitConfig, FitResult, fit
from casl.learner.margins import run_world

log = logging.getLogger(__name__)

HEAT_RESOLUTION = 0.04  # [m] heat-map cell
UNCERTAINTY_RESOLUTION = 0.1  # [m] (the measure varies over a kernel width, 0.25-0.3 m)
UNCERTAINTY_COLOR = (120, 40, 170)


@dataclass(frozen=True)
class FloorDrawing:
    """Everything drawn of one model over one floor, ready for the scene."""

    bounds: tuple[float, float, float, float]
    image: np.ndarray  # (ny, nx, 3) uint8, row 0 = largest y
    zero: np.ndarray  # (k, 2, 2) segments of h = 0
    comfort: np.ndarray  # (k, 2, 2) the user's "too close for me" level
    levels: np.ndarray  # (k, 2, 2) the user's other levels
    blamed: np.ndarray  # (k, 2) failure samples in {h < 0}
    exonerated: np.ndarray  # (k, 2) failure samples kept safe
    comfort_level: float | None
    level_values: tuple[float, ...]
    uncertainty: np.ndarray | None = None  # (ny, nx, 4) uint8 RGBA, row 0 = largest y
    flipped: np.ndarray | None = None  # (k, 2, 2) outline of the floor whose sign of h the refit
    # changed (None: no previous model to compare with)
    safe: np.ndarray | None = None  # (ny, nx) bool: h >= 0 on the FLIP_RESOLUTION grid, what the
    # next refit's outline compares with (flip_outline), drawn here once rather than each refit


@dataclass(frozen=True)
class FitProduct:
    result: FitResult | None  # None when drawn from a stored model
    model: SafetyModel
    drawing: FloorDrawing
    fit_time: float  # [s] build + solve
    draw_time: float  # [s]
    suggestions: tuple[
        Suggestion, ...
    ] = ()  # casl.active.suggest's, best first (drive and compare)


def draw_model(
    model: SafetyModel,
    bounds: tuple[float, float, float, float],
    labels: list[str],
    rewards: list[float],
    credit: CreditAssignment | None = None,
    *,
    samples: np.ndarray | None = None,
    failures: np.ndarray | None = None,
    resolution: float = HEAT_RESOLUTION,
) -> FloorDrawing:
    """The heat map, the h = 0 contour, the user's levels and the credit markers of ``model``.
    ``samples (k, 2)``: the barrier points the model was fitted to; the floor farther than
    ``render.UNEXPLORED_SIGMAS`` sigma from all of them is hatched grey (unexplored).
    ``failures (f, 2)``: those of the failed runs. ``h < 0`` that far from every failure was
    taught by nothing (the model's prior for empty space pulls ``h`` down beside a clean run): it
    is hatched too, "no evidence here", and solid red is left to what a failure taught."""
    xs, ys = render.floor_grid(bounds, resolution)
    H = render.rbf_grid(model.centers, model.theta, model.kernel_widths, model.bias, xs, ys)
    levels = render.user_levels(labels, rewards)
    scale = max([*levels.levels, levels.comfort or 0.0, 0.2])
    image = render.colorize(H, unsafe_scale=0.5, safe_scale=scale)
    if samples is not None:
        reach = render.UNEXPLORED_SIGMAS * model.sigma
        explored = render.explored_mask(xs, ys, samples, reach)
        if failures is not None:
            taught = render.explored_mask(xs, ys, failures, reach)
            explored &= (H >= 0) | taught
        image = render.shade_unexplored(image, explored)
    zero = render.contour_segments(H, xs, ys, 0.0)
    comfort = (
        render.contour_segments(H, xs, ys, levels.comfort)
        if levels.comfort is not None
        else np.zeros((0, 2, 2))
    )
    others = [render.contour_segments(H, xs, ys, v) for v in levels.levels]
    empty = np.zeros((0, 2))
    return FloorDrawing(
        safe=safe_grid(model, bounds),
        bounds=tuple(float(b) for b in bounds),  # type: ignore[arg-type]
        image=image,
        zero=zero,
        comfort=comfort,
        levels=np.concatenate(others) if others else np.zeros((0, 2, 2)),
        blamed=credit.points[credit.blamed] if credit is not None else empty,
        exonerated=credit.points[credit.exonerated] if credit is not None else empty,
        comfort_level=levels.comfort,
        level_values=levels.levels,
    )


FLIP_RESOLUTION = 0.08  # [m] the grid the sign flips of a refit are found on


def safe_grid(
    model: SafetyModel,
    bounds: tuple[float, float, float, float],
    *,
    resolution: float = FLIP_RESOLUTION,
) -> np.ndarray:
    """``(ny, nx)`` bool: ``h >= 0`` on the floor's grid of ``resolution`` (row ``i`` is ``y``)."""
    xs, ys = render.floor_grid(bounds, resolution)
    return render.rbf_grid(model.centers, model.theta, model.kernel_widths, model.bias, xs, ys) >= 0


def flip_outline(
    before: np.ndarray,
    after: np.ndarray,
    bounds: tuple[float, float, float, float],
    *,
    resolution: float = FLIP_RESOLUTION,
) -> np.ndarray:
    """``(k, 2, 2)`` segments outlining the cells where the :func:`safe_grid` ``before`` and
    ``after`` (of the same ``bounds`` and ``resolution``) differ."""
    xs, ys = render.floor_grid(bounds, resolution)
    return render.contour_segments((before != after).astype(float), xs, ys, 0.5)


def sign_flips(
    old: SafetyModel,
    new: SafetyModel,
    bounds: tuple[float, float, float, float],
    *,
    resolution: float = FLIP_RESOLUTION,
) -> np.ndarray:
    """``(k, 2, 2)`` segments outlining the floor where ``h`` changed sign from ``old`` to
    ``new`` (safe became unsafe or the reverse): what a refit changed, however far from the run
    that caused it. A refit's drawings carry their :func:`safe_grid` (``FloorDrawing.safe``), so
    the server outlines the flips from those (:func:`flips_between`) without evaluating ``h``."""
    before = safe_grid(old, bounds, resolution=resolution)
    after = safe_grid(new, bounds, resolution=resolution)
    return flip_outline(before, after, bounds, resolution=resolution)


def flips_between(
    old: FitProduct, new: FitProduct, bounds: tuple[float, float, float, float]
) -> np.ndarray:
    """:func:`sign_flips` of two products' models, from their drawings' :func:`safe_grid` when
    both carry one of these ``bounds`` (a grid lookup, in the server's process: 1 ms where
    evaluating both models took 50-80 ms), else from the models."""
    a, b = old.drawing.safe, new.drawing.safe
    if (
        a is not None
        and b is not None
        and a.shape == b.shape
        and old.drawing.bounds == tuple(float(v) for v in bounds) == new.drawing.bounds
    ):
        return flip_outline(a, b, bounds)
    return sign_flips(old.model, new.model, bounds)


def draw_uncertainty(
    model: SafetyModel | FitResult,
    dataset: Dataset,
    bounds: tuple[float, float, float, float],
    *,
    resolution: float = UNCERTAINTY_RESOLUTION,
) -> np.ndarray:
    """The uncertainty of ``h`` (:func:`casl.uncertainty_of`, the measure the suggestions use)
    as a violet RGBA image, opaque where it is largest and clear where ``h`` is sure."""
    xs, ys = render.floor_grid(bounds, resolution)
    gx, gy = np.meshgrid(xs, ys[::-1])  # row 0 = largest y, as the heat map
    m = model.model if isinstance(model, FitResult) else model
    # h on the grid as the heat map has it (one matrix product: render.rbf_grid), not a kernel
    # row per grid point (SafetyModel.h): 10-30x faster on the floor's grid
    h = render.rbf_grid(m.centers, m.theta, m.kernel_widths, m.bias, xs, ys)[::-1].ravel()
    u = uncertainty_of(model, dataset, measure=SUGGEST_MEASURE).points(
        np.column_stack([gx.ravel(), gy.ravel()]), h=h
    )
    u = (u / max(float(u.max()), 1e-12)).reshape(gx.shape)
    image = np.empty((*gx.shape, 4), dtype=np.uint8)
    image[..., :3] = UNCERTAINTY_COLOR
    image[..., 3] = np.round(220 * u).astype(np.uint8)
    return image


def suggestions_for(dataset: Dataset, result: FitResult) -> tuple[Suggestion, ...]:
    """Drive suggestions, then compare questions between runs the user has ranked, for the
    bundled world the dataset names (none without one)."""
    name = (dataset.model_extra or {}).get("world")
    if not isinstance(name, str) or name not in list_worlds():
        return ()
    world = World.load(name)
    found: list[Suggestion] = []
    for kinds, k in ((("drive",), 3), (("compare",), 20)):
        try:
            found += suggest(dataset, world, k=k, result=result, kinds=kinds)  # type: ignore[arg-type]
        except CaslError:  # nothing of this kind to suggest
            continue
    ranked = {d.id for d in dataset.successes if d.rank is not None}
    return tuple(s for s in found if s.kind == "drive" or set(s.runs) <= ranked)


def barrier_points(model: SafetyModel, states: list[np.ndarray]) -> np.ndarray:
    """The points ``(k, 2)`` where ``model`` read ``h`` along the runs ``states`` (for the
    wheelchair, the rim of its footprint)."""
    if not states:
        return np.zeros((0, 2))
    return model.barrier_points(np.concatenate(states))[:, model.points.learned].reshape(-1, 2)


def compute(
    dataset: Dataset, config: FitConfig, bounds: tuple[float, float, float, float]
) -> FitProduct:
    """Fit ``h`` to ``dataset`` and draw it (runs in the solver process; raises on failure).

    A margins fit (``config.space == "margins"``) reads the runs of every world they name and
    is drawn on the floor of the world the dataset names (``world``, the tab's)."""
    result = fit(dataset, config)
    if isinstance(result.model, MarginModel):
        return _margins_product(result, dataset, bounds)
    t0 = time.perf_counter()
    drawing = draw_model(
        result.model,
        bounds,
        [d.label for d in dataset.demonstrations],
        [d.reward for d in dataset.demonstrations],
        result.credit,
        samples=barrier_points(result.model, [d.states for d in dataset.demonstrations]),
        failures=barrier_points(result.model, [d.states for d in dataset.failures]),
    )
    drawing = replace(drawing, uncertainty=draw_uncertainty(result, dataset, bounds))
    return FitProduct(
        result=result,
        model=result.model,
        drawing=drawing,
        fit_time=result.build_time + result.solve_time,
        draw_time=time.perf_counter() - t0,
        suggestions=suggestions_for(dataset, result),
    )


def _margins_product(
    result: FitResult, dataset: Dataset, bounds: tuple[float, float, float, float]
) -> FitProduct:
    """A margins model drawn on the tab's world: the floor model the assist reads, the blame of
    this world's failed runs; no unexplored hatching (the clearance is known everywhere)."""
    t0 = time.perf_counter()
    name = (dataset.model_extra or {}).get("world")
    if not isinstance(name, str) or name not in list_worlds():
        raise InvalidConfig(f"a margins model is drawn on a bundled world, not {name!r}")
    world = World.load(name)
    floor = result.floor_model(world)
    credit = result.credit
    here = credit.in_world(world.name)
    # A level at h's plateau (the most room's h: a comfortable run's reward, often) has no
    # edge to draw, only the floor lattice's ripples: such levels are left out.
    plateau = 0.9 * float(floor.info["margins"]["highest"])
    shown = [d for d in dataset.demonstrations if d.reward < plateau]
    drawing = draw_model(floor, bounds, [d.label for d in shown], [d.reward for d in shown])
    drawing = replace(
        drawing,
        blamed=credit.points[credit.blamed & here],
        exonerated=credit.points[credit.exonerated & here],
    )
    draw_time = time.perf_counter() - t0
    return FitProduct(
        result=result,
        model=floor,
        drawing=drawing,
        fit_time=result.build_time + result.solve_time,
        draw_time=draw_time,
        suggestions=suggestions_for(runs_in(dataset, world.name), result),
    )


def runs_in(dataset: Dataset, name: str) -> Dataset:
    """The runs of ``dataset`` driven in world ``name``, as a dataset naming that world: what to
    drive next there is read from them (:func:`casl.suggest` fits that floor's own ``h``)."""
    here = [d for d in dataset.demonstrations if run_world(d, dataset) == name]
    return Dataset.model_validate(
        {
            **dataset.model_dump(exclude={"demonstrations", "worlds"}),
            "world": name,
            "demonstrations": here,
        }
    )


def _warm_up() -> bool:
    import cvxpy  # noqa: F401  (the first fit would otherwise pay for these imports)

    import casl.learner  # noqa: F401

    return True


@dataclass(frozen=True)
class FitJob:
    """What ``load`` returns: the data of one fit (None from ``load``: nothing to fit)."""

    dataset: Dataset
    config: FitConfig
    bounds: tuple[float, float, float, float]
    context: Any = None  # handed back in the outcome (e.g. the run ids the fit saw)


@dataclass(frozen=True)
class FitOutcome:
    key: Hashable
    job: FitJob | None
    product: FitProduct | None
    error: str | None
    requested: float  # time.monotonic() of the first request this fit answers
    finished: float

    @property
    def latency(self) -> float:
        """[s] from the first request to the outcome (debounce, queue, load, fit and draw)."""
        return self.finished - self.requested


@dataclass
class _Pending:
    load: Callable[[], FitJob | None]
    on_start: Callable[[], None] | None
    on_done: Callable[[FitOutcome], None]
    first: float
    due: float
    order: int = field(default=0)


class FitService:
    """Debounced background refits (see the module docstring).

    ``processes=False`` runs :func:`compute` in the worker thread itself (tests, or a platform
    without ``spawn``). ``clock``: the time of requests and fits [s] (a test passes one it steps
    by hand, as :class:`app.drive.DriveInput` allows); waits still time out in real seconds.
    """

    def __init__(
        self,
        *,
        debounce: float = 0.25,
        max_delay: float = 1.0,
        processes: bool = True,
        compute_fn: Callable[
            [Dataset, FitConfig, tuple[float, float, float, float]], FitProduct
        ] = compute,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.debounce = float(debounce)
        self._clock = clock  # [s] when requests come and fits start (a test's clock steps)
        self.max_delay = float(max_delay)
        self._compute = compute_fn
        self._processes = processes
        self._pool: ProcessPoolExecutor | None = None
        self._cond = threading.Condition()
        self._pending: dict[Hashable, _Pending] = {}
        self._running: Hashable | None = None
        self._closed = False
        self._counter = 0
        self._last: dict[Hashable, float] = {}  # the time of each key's latest request
        self.fits = 0
        self.failures = 0
        self._thread = threading.Thread(target=self._loop, name="casl-fit", daemon=True)
        self._thread.start()

    # -- public -------------------------------------------------------------------------------

    def submit(
        self,
        key: Hashable,
        load: Callable[[], FitJob | None],
        on_done: Callable[[FitOutcome], None],
        on_start: Callable[[], None] | None = None,
    ) -> None:
        """Ask for a fit of ``key``: at once if ``key`` has been quiet for ``debounce``, else
        with the requests within ``debounce`` of each other as one (module docstring)."""
        now = self._clock()
        with self._cond:
            if self._closed:
                return
            old = self._pending.get(key)
            first = old.first if old is not None else now
            quiet = (
                old is None
                and self._running != key
                and now - self._last.get(key, -math.inf) >= self.debounce
            )
            self._last[key] = now
            self._counter += 1
            self._pending[key] = _Pending(
                load=load,
                on_start=on_start,
                on_done=on_done,
                first=first,
                # A request that is due already stays due, and starts on the newest data.
                due=now
                if quiet or (old is not None and old.due <= now)
                else min(now + self.debounce, first + self.max_delay),
                order=self._counter,
            )
            self._cond.notify_all()

    def busy(self, key: Hashable) -> bool:
        with self._cond:
            return self._running == key or key in self._pending

    def pending(self, key: Hashable) -> bool:
        """A fit of ``key`` is waiting (not counting one running now)."""
        with self._cond:
            return key in self._pending

    def idle(self) -> bool:
        with self._cond:
            return self._running is None and not self._pending

    def wait_idle(self, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._running is not None or self._pending:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
            return True

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        if self._pool is not None:
            stop_pool(self._pool)
            self._pool = None

    def warm_up(self) -> None:
        """Start the solver process now (imports take seconds), off the caller's thread."""
        if not self._processes:
            return
        threading.Thread(target=self._warm, name="casl-fit-warmup", daemon=True).start()

    # -- worker -------------------------------------------------------------------------------

    def _warm(self) -> None:
        try:
            self._executor().submit(_warm_up).result(timeout=120)
        except Exception:  # no solver process on this machine: fit in the worker thread instead
            if self._closed:  # closed while it started: close() ended the process on purpose
                return
            log.exception("the solver process did not start; fitting in a thread from now on")
            self._processes = False

    def _executor(self) -> ProcessPoolExecutor:
        with self._cond:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=1,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=fit_process,
                    initargs=(os.getpid(),),
                )
            return self._pool

    def _next(self) -> tuple[Hashable, _Pending] | None:
        with self._cond:
            while not self._closed:
                if self._pending:
                    key, item = min(self._pending.items(), key=lambda kv: (kv[1].due, kv[1].order))
                    wait = item.due - self._clock()
                    if wait <= 0:
                        del self._pending[key]
                        self._running = key
                        return key, item
                    self._cond.wait(wait)
                else:
                    self._cond.wait()
            return None

    def _loop(self) -> None:
        while True:
            nxt = self._next()
            if nxt is None:
                return
            key, item = nxt
            try:
                outcome = self._run(key, item)
                try:
                    item.on_done(outcome)
                except (KeyboardInterrupt, SystemExit):
                    raise
                except BaseException:
                    log.exception("fit callback for %r failed", key)
            finally:
                with self._cond:
                    self._running = None
                    self._cond.notify_all()

    def _run(self, key: Hashable, item: _Pending) -> FitOutcome:
        job: FitJob | None = None
        try:
            job = item.load()
            if job is None:
                return FitOutcome(key, None, None, None, item.first, self._clock())
            if item.on_start is not None:
                item.on_start()
            if self._processes:
                product = self._in_process(job)
            else:
                product = self._compute(job.dataset, job.config, job.bounds)
            self.fits += 1
            return FitOutcome(key, job, product, None, item.first, self._clock())
        except CaslError as exc:
            message = str(exc)
        except BrokenProcessPool:
            message = "the solver process crashed; it has been restarted"
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # a bug or a solver panic (a Rust extension raises a
            # BaseException) must not end the only fit thread while requests keep queueing
            log.exception("fit of %r failed", key)
            message = f"unexpected {type(exc).__name__}: {exc}"
        self.failures += 1
        return FitOutcome(key, job, None, message, item.first, self._clock())

    def _in_process(self, job: FitJob) -> FitProduct:
        try:
            return (
                self._executor().submit(self._compute, job.dataset, job.config, job.bounds).result()
            )
        except BrokenProcessPool:
            with self._cond:
                pool, self._pool = self._pool, None
            if pool is not None:
                stop_pool(pool)
            raise


__all__ = [
    "FitJob",
    "FitOutcome",
    "FitProduct",
    "FitService",
    "FloorDrawing",
    "barrier_points",
    "compute",
    "draw_model",
    "draw_uncertainty",
    "flip_outline",
    "flips_between",
    "safe_grid",
    "suggestions_for",
]
