"""app.ticks.run_tick: every driving tab's chair stepped in one pass, each tab on its own."""

from __future__ import annotations

import logging

import pytest

from app.tabstate import StepPlan, TabState, TickReport
from app.ticks import run_tick
from casl.data.world import World


class FakeTab:
    """A tab recording a run in ``world`` and driving straight on; ``fails`` names the pass in
    which it raises (``begin``, ``end``) or None."""

    def __init__(self, tab_id: int, world: World, fails: str | None = None):
        self.id = tab_id
        self.state = TabState()
        self.state.change_world(world)
        self.state.set_start(4)
        assert self.state.start_run() is None
        self.fails = fails
        self.drawn: list[TickReport] = []

    def tick_begin(self, k: int) -> StepPlan | TickReport | None:
        if self.fails == "begin":
            raise RuntimeError("a bug in this tab's plan")
        return self.state.begin_step((0.4, 0.3), trail=False)

    def tick_end(self, k: int, report: TickReport, *, grouped: bool = False) -> None:
        if self.fails == "end":
            raise RuntimeError("a bug in this tab's drawing")
        self.drawn.append(report)

    @property
    def steps(self) -> int:
        assert self.state.sim is not None
        return len(self.state.sim.path()) - 1


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("paper")


def test_a_tab_that_raises_leaves_the_others_ticking(world, caplog):
    good, bad_plan, bad_drawing = (
        FakeTab(1, world),
        FakeTab(2, world, "begin"),
        FakeTab(3, world, "end"),
    )
    with caplog.at_level(logging.ERROR, logger="app.ticks"):
        for k in range(5):
            run_tick([bad_plan, good, bad_drawing], k)
    assert good.steps == 5 and len(good.drawn) == 5
    assert bad_plan.steps == 0
    assert bad_drawing.steps == 5  # its chair moved; only its drawing failed
    assert "tick of tab 2 failed" in caplog.text and "drawing the tick of tab 3" in caplog.text
    assert bad_drawing.state.lock.acquire(blocking=False)  # no lock left held by the tick


def test_a_tab_whose_state_another_thread_holds_is_skipped_not_waited_for(world):
    """A user action holding a tab's lock (here: this thread, so a blocking tick would hang)
    costs that tab its ticks while it holds it, and the others none."""
    free, held = FakeTab(1, world), FakeTab(2, world)
    held.state.lock.acquire()
    try:
        for k in range(4):
            assert run_tick([held, free], k) == 1
    finally:
        held.state.lock.release()
    assert free.steps == 4 and held.steps == 0
    run_tick([held, free], 4)
    assert held.steps == 1 and free.steps == 5


def test_the_batched_tick_moves_each_chair_as_its_own_step_would(world):
    batched = [FakeTab(i, world) for i in range(3)]
    alone = [FakeTab(i, world) for i in range(3)]
    for k in range(50):
        run_tick(batched, k)
        run_tick(alone, k, batch=False)
    for a, b in zip(batched, alone, strict=True):
        assert a.state.sim.path().tobytes() == b.state.sim.path().tobytes()
