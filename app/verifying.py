"""Verifying each new model in the background, for the *Verify* layer.

After every refit (or a stored model drawn on opening a world) the tab asks :class:`VerifyService`
for :func:`casl.verify` of the model on its world with the defaults (the app's assist,
``casl.VerifyConfig()``). One worker thread runs the newest request of each key in a separate
process (as :mod:`app.fitting` runs the fit), so neither the 50 Hz driving loop nor viser's
callbacks wait; a request made while one is running replaces any still waiting. What comes back
is drawn on the floor (:class:`VerifyDrawing`); a failure is reported in words and the tab keeps
the last good layer.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
from collections.abc import Callable, Hashable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.pools import exit_with_parent, stop_pool
from casl.assessment.verification import VerifyConfig, verify
from casl.core.errors import CaslError
from casl.core.model import SafetyModel
from casl.data.world import World

log = logging.getLogger(__name__)

# RGBA of the raster codes of :meth:`casl.Verification.floor_raster` (0: nothing, transparent):
# unknown amber, violated dark wine (not the heat map's red: a different meaning), false-safe
# magenta
COLORS = np.array(
    [(0, 0, 0, 0), (240, 170, 30, 150), (110, 0, 50, 210), (190, 0, 190, 230)], dtype=np.uint8
)


@dataclass(frozen=True)
class VerifyDrawing:
    """The *Verify* layer of one model: an RGBA image over the floor and the summary in words."""

    bounds: tuple[float, float, float, float]  # the image's extent [m]
    image: np.ndarray  # (ny, nx, 4) uint8, row 0 = largest y
    summary: str
    seconds: float


def compute(
    model_doc: dict[str, Any], world_doc: dict[str, Any], config: VerifyConfig | None = None
) -> VerifyDrawing:
    """Verify the model on the world and draw it (runs in the worker process)."""
    model = SafetyModel.from_json_dict(model_doc)
    world = World.from_json_dict(world_doc)
    v = verify(model, world, config)
    raster = v.floor_raster()  # [i, j] = (x, y)
    image = COLORS[raster.T[::-1]]
    x0, y0 = v.origin
    bounds = (x0, x0 + raster.shape[0] * v.step, y0, y0 + raster.shape[1] * v.step)
    return VerifyDrawing(bounds, np.ascontiguousarray(image), v.describe(), v.seconds)


@dataclass
class _Request:
    model: SafetyModel
    world: World
    on_done: Callable[[VerifyDrawing | None, str | None], None]


class VerifyService:
    """Background verification, newest request per key first (module docstring).
    ``processes=False`` verifies in the worker thread (tests); ``config``: the grid (default
    :class:`casl.VerifyConfig`'s, the CLI's), read at each request (a test may set a coarser
    one on a running server)."""

    def __init__(self, *, processes: bool = True, config: VerifyConfig | None = None):
        self._processes = processes
        self.config = config
        self._pool: ProcessPoolExecutor | None = None
        self._cond = threading.Condition()
        self._pending: dict[Hashable, _Request] = {}
        self._running: Hashable | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="casl-verify", daemon=True)
        self._thread.start()

    def submit(
        self,
        key: Hashable,
        model: SafetyModel,
        world: World,
        on_done: Callable[[VerifyDrawing | None, str | None], None],
    ) -> None:
        """Verify ``model`` on ``world``; ``on_done(drawing, error)`` runs on the worker thread."""
        with self._cond:
            if self._closed:
                return
            self._pending[key] = _Request(model, world, on_done)
            self._cond.notify_all()

    def busy(self, key: Hashable) -> bool:
        with self._cond:
            return self._running == key or key in self._pending

    def wait_idle(self, timeout: float = 60.0) -> bool:
        with self._cond:
            return self._cond.wait_for(
                lambda: self._running is None and not self._pending, timeout=timeout
            )

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._pending.clear()
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        if self._pool is not None:
            stop_pool(self._pool)
            self._pool = None

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                key = next(iter(self._pending))
                request = self._pending.pop(key)
                self._running = key
            try:
                drawing, error = self._run(request), None
            except CaslError as exc:
                drawing, error = None, str(exc)
            except Exception as exc:  # a bug or a dead process must not end the only verify thread
                if self._closed:  # close() ended the verifying process on purpose
                    with self._cond:
                        self._running = None
                        self._cond.notify_all()
                    return
                if isinstance(exc, BrokenProcessPool):
                    error = "the verifying process crashed; it has been restarted"
                else:
                    log.exception("verification of %r failed", key)
                    error = f"unexpected {type(exc).__name__}: {exc}"
                drawing = None
            try:
                request.on_done(drawing, error)
            except Exception:
                log.exception("verify callback for %r failed", key)
            finally:
                with self._cond:
                    self._running = None
                    self._cond.notify_all()

    def _run(self, request: _Request) -> VerifyDrawing:
        docs = (request.model.to_json_dict(), request.world.to_json_dict(), self.config)
        if not self._processes:
            return compute(*docs)
        with self._cond:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=1,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_verify_process,
                    initargs=(os.getpid(),),
                )
            pool = self._pool
        try:
            return pool.submit(compute, *docs).result()
        except BrokenProcessPool:  # the process died (killed, out of memory): a new one next time
            with self._cond:
                if self._pool is pool:
                    self._pool = None
            stop_pool(pool)
            raise


def _verify_process(parent: int) -> None:
    """In the verify process: yield the CPU to the server, its driving loop and the fits, and
    exit when the server is gone."""
    try:
        os.nice(19)
    except OSError:  # not allowed here: run at the normal priority
        pass
    exit_with_parent(parent)


__all__ = ["COLORS", "VerifyDrawing", "VerifyService", "compute"]
