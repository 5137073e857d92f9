"""The app's solver processes (the fit's and the verification's): each exits when the server is
gone, and stopping them leaves no hang or traceback at exit."""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor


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


__all__ = ["exit_with_parent", "stop_pool"]
