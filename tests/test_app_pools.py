"""app.pools: a solver pool stopped in the middle of a job leaves nothing running."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from app.pools import blas_threads, fit_process, stop_pool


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


SERVER = {
    # A server in miniature: the service starts its solver process with one job, says the
    # process's pid, and waits to be killed.
    "fit": """
import sys, threading, time
from app.fitting import FitJob, FitService
from casl.simulation.drivers import scripted_dataset
from casl.learner import FitConfig
from casl.data.world import World

if __name__ == "__main__":
    world = World.load("paper")
    job = FitJob(scripted_dataset(world, n_runs=4, seed=0), FitConfig(**world.fit), world.bounds)
    service, done = FitService(debounce=0.0), threading.Event()
    service.submit("k", lambda: job, lambda outcome: done.set())
    done.wait(300)
    print(list(service._pool._processes)[0], flush=True)
    time.sleep(600)
""",
    "verify": """
import threading, time
from app.verifying import VerifyService
from tests.test_app_verifying import CONFIG
from tests.test_verification import half_model, half_world

if __name__ == "__main__":
    service, done = VerifyService(config=CONFIG), threading.Event()
    service.submit("k", half_model(), half_world(), lambda drawing, error: done.set())
    done.wait(300)
    print(list(service._pool._processes)[0], flush=True)
    time.sleep(600)
""",
}


def _gone(pid: int) -> bool:
    """The process has exited (no longer listed, or a zombie nobody has reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1].startswith("Z")
    except OSError:
        return True


@pytest.mark.parametrize("service", sorted(SERVER))
def test_a_solver_process_exits_when_the_server_is_killed(service, tmp_path):
    """A SIGKILL leaves the server no chance to stop its pools; their processes must not live
    on as orphans holding a core."""
    script = tmp_path / "server.py"
    script.write_text(SERVER[service])
    root = Path(__file__).resolve().parents[1]
    server = subprocess.Popen(
        [sys.executable, str(script)],
        cwd=root,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(root)},
    )
    try:
        worker = int(server.stdout.readline())  # the solver process ran its first job
        assert not _gone(worker)
    finally:
        server.kill()
        server.wait(30)
    deadline = time.monotonic() + 30
    while not _gone(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(worker)


def _blas_threads_here() -> int | None:
    """In a pool's process: the threads its OpenBLAS has now (None: no OpenBLAS loaded)."""
    import numpy  # noqa: F401  (numpy's OpenBLAS, as the fit's process has it loaded)

    before = blas_threads(1)
    if before is not None:
        blas_threads(before)
    return before


def test_the_fit_process_computes_on_one_blas_thread():
    import numpy  # noqa: F401

    if not any(
        "openblas" in line.lower() for line in Path("/proc/self/maps").read_text().splitlines()
    ):
        pytest.skip("numpy here uses no OpenBLAS: nothing to set")
    before = blas_threads(1)
    try:
        assert before is not None and blas_threads(1) == 1  # set, and read back
    finally:
        blas_threads(before)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        1, mp_context=context, initializer=fit_process, initargs=(os.getpid(),)
    ) as pool:
        assert pool.submit(_blas_threads_here).result(timeout=120) == 1
