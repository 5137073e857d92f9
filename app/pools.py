"""Stopping the app's solver processes (the fit's and the verification's) without a hang or a
traceback at exit."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor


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


__all__ = ["stop_pool"]
