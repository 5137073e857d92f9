"""The app's solver processes (the fit's and the verification's): each exits when the server is
gone, and stopping them leaves no hang or traceback at exit. The fit's computes on one BLAS
thread (:func:`blas_threads`)."""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

from threadpoolctl import threadpool_info, threadpool_limits


def exit_with_parent(parent: int) -> None:
    """In a solver process (a pool's initializer): exit when the server process ``parent`` is gone
    (even after a SIGKILL, which leaves no chance to shut the pool down), instead of lingering
    as an orphan that holds a core."""

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(0)

    threading.Thread(target=watch, name="casl-parent-watch", daemon=True).start()


def blas_threads(n: int) -> int | None:
    """Set every BLAS this process has loaded (numpy's, scipy's; through threadpoolctl) to ``n``
    threads; return how many the first had, or None if none is loaded (nothing set).

    A refit's drawing is small matrix products (a 200 x 40 by 40 x 250 heat map), on which
    OpenBLAS's threads cost more than they share: on this 2-core machine, loaded, two threads
    took 28-32 ms for a heat map that one thread computes in 1 ms, and a whole refit's drawing,
    uncertainty and suggestions 150-200 ms against 70-100 (``bench/refit.py``). Waiting, its
    threads spin on the cores the server's tick needs."""
    loaded = [lib for lib in threadpool_info() if lib.get("user_api") == "blas"]
    if not loaded:
        return None
    before = int(loaded[0]["num_threads"])
    threadpool_limits(limits=n, user_api="blas")
    return before


def fit_process(parent: int) -> None:
    """The fit's solver process (its pool's initializer): :func:`exit_with_parent`, and one BLAS
    thread (:func:`blas_threads`)."""
    exit_with_parent(parent)
    import numpy  # noqa: F401  (load the OpenBLAS of each before setting it: the fit uses both)
    import scipy.linalg  # noqa: F401

    blas_threads(1)


def stop_pool(pool: ProcessPoolExecutor, timeout: float = 5.0) -> None:
    """Stop ``pool`` without waiting for the job it is running: cancel what is queued, end its
    worker processes and wait (at most ``timeout``) for its manager thread. Left running, that
    thread can close its wake-up pipe while the interpreter's exit hook writes to it (CPython
    3.11: ``OSError: [Errno 9] Bad file descriptor`` in ``concurrent.futures.process`` after a
    SIGTERM). The pool's processes and manager thread are private attributes, read defensively."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)  # shutdown() forgets both
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    if manager is not None:
        manager.join(timeout)


__all__ = ["blas_threads", "exit_with_parent", "fit_process", "stop_pool"]
