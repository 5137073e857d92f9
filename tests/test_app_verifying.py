"""app.verifying: the Verify layer is computed in the background, drawn over the floor, and a
model that cannot be verified is reported in words."""

from __future__ import annotations

import threading

import numpy as np

from app.verifying import COLORS, VerifyService, compute
from casl.assessment.verification import VerifyConfig
from tests.test_verification import half_model, half_world

CONFIG = VerifyConfig(cell=0.05, min_cell=0.05, headings=8)


def test_compute_draws_violated_unknown_and_false_safe_floor():
    world = half_world()
    d = compute(half_model().to_json_dict(), world.to_json_dict(), CONFIG)
    assert d.image.dtype == np.uint8 and d.image.shape[2] == 4
    xmin, xmax, ymin, ymax = d.bounds
    assert (xmin, ymin) == (world.bounds[0], world.bounds[2])
    assert np.isclose(xmax - xmin, d.image.shape[1] * 0.05)
    colours = {tuple(c) for c in d.image.reshape(-1, 4).tolist()}
    assert {tuple(COLORS[2]), tuple(COLORS[3])} <= colours  # violated and false-safe floor
    # The false-safe floor is where the obstacle is, in the image's rows (row 0 = largest y).
    row = int((ymax - 0.6) / 0.05)
    col = int((-0.9 - xmin) / 0.05)
    assert tuple(d.image[row, col]) == tuple(COLORS[3])
    assert "certified" in d.summary and "false-safe area" in d.summary


def test_the_service_verifies_in_the_background_and_reports_failures():
    service = VerifyService(processes=False, config=CONFIG)
    got: list[tuple[object, object]] = []
    done = threading.Event()

    def on_done(drawing: object, error: object) -> None:
        got.append((drawing, error))
        done.set()

    try:
        service.submit("tab", half_model(), half_world(), on_done)
        assert done.wait(60)
        assert got[0][0] is not None and got[0][1] is None
        done.clear()
        from casl import SafetyModel

        other = SafetyModel(sigma=0.3, centers=[[0.0, 0.0]], theta=[1.0], bias=0.0)
        service.submit("tab", other, half_world(), on_done)
        assert done.wait(60)
        assert got[1][0] is None and "unicycle" in str(got[1][1])
        assert service.wait_idle(10)
    finally:
        service.close()


def test_a_verifying_process_that_dies_is_reported_and_the_next_request_gets_a_new_one():
    import os
    import queue
    import signal

    service = VerifyService(processes=True, config=CONFIG)
    got: queue.Queue[tuple[object, object]] = queue.Queue()
    try:
        service.submit("tab", half_model(), half_world(), lambda d, e: got.put((d, e)))
        drawing, error = got.get(timeout=120)  # the process started and verified once
        assert drawing is not None and error is None
        assert service._pool is not None
        (pid,) = list(service._pool._processes)
        os.kill(pid, signal.SIGKILL)  # the verifying process this test started dies
        service.submit("tab", half_model(), half_world(), lambda d, e: got.put((d, e)))
        drawing, error = got.get(timeout=120)
        assert drawing is None and "crashed" in str(error)
        service.submit("tab", half_model(), half_world(), lambda d, e: got.put((d, e)))
        drawing, error = got.get(timeout=120)
        assert drawing is not None and error is None
    finally:
        service.close()
