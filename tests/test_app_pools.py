"""app.pools: a solver pool stopped in the middle of a job leaves nothing running."""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from app.pools import stop_pool


def _start_then_sleep(marker: str) -> None:
    Path(marker).write_text("started")
    time.sleep(600)


def test_stopping_a_pool_in_the_middle_of_a_job_ends_its_processes_and_manager_thread(tmp_path):
    marker = tmp_path / "started"
    pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    running = pool.submit(_start_then_sleep, str(marker))
    queued = pool.submit(time.sleep, 600)
    deadline = time.monotonic() + 120
    while not marker.exists() and time.monotonic() < deadline:  # the job is in progress
        time.sleep(0.02)
    assert marker.exists()
    processes, manager = list(pool._processes.values()), pool._executor_manager_thread
    assert processes and manager is not None and manager.is_alive()
    stop_pool(pool, timeout=60)
    assert not manager.is_alive()  # what the interpreter's exit hook would race with
    assert all(p.exitcode is not None for p in processes)
    assert running.done() and queued.done()  # ended with the process: nobody waited for them
