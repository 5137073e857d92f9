"""app.fitting: debounced background refits, failures that keep the service alive, the drawing;
app.profiles: the shared profile state the tabs draw; app.text: escaping for viser's markdown."""

from __future__ import annotations

import os
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.fitting import (
    FLIP_RESOLUTION,
    HEAT_RESOLUTION,
    FitJob,
    FitOutcome,
    FitService,
    compute,
    draw_model,
    flips_between,
    safe_grid,
    sign_flips,
)
from app.profiles import ProfileHub
from app.text import md
from casl.core.errors import FitError, InvalidConfig
from casl.data.world import World
from casl.drawing import render
from casl.learner import FitConfig, fit_config_for
from casl.simulation.drivers import scripted_dataset
from casl.storage import Store

BOUNDS = (0.0, 8.0, 0.0, 8.0)


@pytest.fixture(scope="module")
def world() -> World:
    return World.load("paper")


@pytest.fixture(scope="module")
def examples(world):
    return scripted_dataset(world, n_runs=8, seed=1)


class Recorder:
    def __init__(self) -> None:
        self.outcomes: list[FitOutcome] = []
        self.event = threading.Event()

    def __call__(self, outcome: FitOutcome) -> None:
        self.outcomes.append(outcome)
        self.event.set()


def test_compute_fits_and_draws_the_floor(examples, world):
    product = compute(examples, FitConfig(**world.fit), world.bounds)
    d = product.drawing
    assert d.image.dtype == np.uint8 and d.image.shape[2] == 3
    assert len(d.zero) > 0  # the obstacle is cut out by h = 0
    assert len(d.blamed) + len(d.exonerated) == sum(len(x) for x in examples.failures)
    assert len(d.blamed) > 0 and len(d.exonerated) > 0
    # the markers are this fit's own credit assignment, sample for sample
    assert product.result is not None
    credit = product.result.credit
    np.testing.assert_array_equal(d.blamed, credit.points[credit.blamed])
    np.testing.assert_array_equal(d.exonerated, credit.points[credit.exonerated])


def test_a_clean_first_run_gets_no_red_band_the_prior_is_hatched_not_learned(examples, world):
    """One run that reached the goal, no crash: h < 0 beside its corridor is the prior for empty
    space, drawn hatched ("no evidence here"), not solid red ("learned unsafe")."""
    one = examples.with_demonstrations(examples.successes[:1])
    product = compute(one, fit_config_for(one, world).config, world.bounds)  # the app's settings
    image = product.drawing.image
    red = (image[..., 0] > 150) & (image[..., 1] < 90) & (image[..., 2] < 90)
    assert not red.any()
    m = product.model
    xs, ys = render.floor_grid(world.bounds, HEAT_RESOLUTION)
    H = render.rbf_grid(m.centers, m.theta, m.kernel_widths, m.bias, xs, ys)
    assert (H < 0).mean() > 0.05  # the prior does pull h below 0 somewhere: it is hatched there
    crashed = compute(examples, FitConfig(**world.fit), world.bounds).drawing.image
    assert ((crashed[..., 0] > 150) & (crashed[..., 1] < 90)).any()  # a crash still shows red


def test_sign_flips_outline_what_a_refit_turned_over_and_nothing_else(examples, world):
    config = fit_config_for(examples, world).config
    before = compute(
        examples.with_demonstrations(examples.demonstrations[:-3]), config, world.bounds
    )
    after = compute(examples, config, world.bounds)
    assert len(sign_flips(after.model, after.model, world.bounds)) == 0
    flips = sign_flips(before.model, after.model, world.bounds)
    assert len(flips) > 0
    xs, ys = render.floor_grid(world.bounds, FLIP_RESOLUTION)  # the heat map's h, coarser

    def safe(m):
        return render.rbf_grid(m.centers, m.theta, m.kernel_widths, m.bias, xs, ys) >= 0

    gx, gy = np.meshgrid(xs, ys)
    turned = np.column_stack([gx.ravel(), gy.ravel()])[
        (safe(before.model) != safe(after.model)).ravel()
    ]
    mid = flips.mean(axis=1)  # each segment's middle lies beside floor whose sign flipped
    gap = np.hypot(*(mid[:, None, :] - turned[None]).transpose(2, 0, 1)).min(axis=1)
    assert gap.max() <= FLIP_RESOLUTION


def test_flips_between_products_read_their_drawings_sign_grids_not_the_models(examples, world):
    config = fit_config_for(examples, world).config
    before = compute(
        examples.with_demonstrations(examples.demonstrations[:-3]), config, world.bounds
    )
    after = compute(examples, config, world.bounds)
    assert np.array_equal(after.drawing.safe, safe_grid(after.model, world.bounds))
    flips = flips_between(before, after, world.bounds)
    assert len(flips) > 0
    np.testing.assert_array_equal(flips, sign_flips(before.model, after.model, world.bounds))
    # the outline comes from the grids the drawings carry: a model swapped behind them is not read
    blank = replace(after.model, theta=np.zeros_like(after.model.theta))
    np.testing.assert_array_equal(
        flips_between(before, replace(after, model=blank), world.bounds), flips
    )
    # a drawing without a grid (or of other bounds) falls back to the models
    bare = replace(after, drawing=replace(after.drawing, safe=None))
    np.testing.assert_array_equal(flips_between(before, bare, world.bounds), flips)


def test_a_refit_outlines_the_sign_flips_of_the_model_it_replaces(tmp_path, world):
    store = Store(tmp_path / "casl.db")
    store.create_profile("flo")
    service = FitService(debounce=0.05, processes=False)
    hub = ProfileHub(store.open_profile("flo"), service)
    try:
        runs = scripted_dataset(world, n_runs=8, seed=1)
        hub.load_examples(world, runs)
        assert service.wait_idle(120)
        assert hub.view("paper").product.drawing.flipped is None  # nothing to compare with
        first = next(r for r in hub.view("paper").runs if not r.failed)
        hub.rate(world, first.id, 1)
        assert service.wait_idle(120)
        assert hub.view("paper").product.drawing.flipped is not None
    finally:
        service.close()
        store.close()


def test_draw_model_marks_the_comfort_level_only_with_semisafe_runs(examples, world):
    model = compute(examples, FitConfig(**world.fit), world.bounds).model
    plain = draw_model(model, world.bounds, ["safe", "safe"], [0.5, 1.0])
    assert plain.comfort_level is None and len(plain.comfort) == 0
    split = draw_model(model, world.bounds, ["semisafe", "safe"], [0.3, 1.0])
    assert split.comfort_level == pytest.approx(1.0)


class FakeClock:
    """A clock the test steps by hand (``FitService(clock=...)``). It counts its reads, so that
    a test can wait until the fit thread has looked at the time twice since a step: it has then
    either started a fit or gone back to waiting (each wait times out and reads the time again)."""

    def __init__(self) -> None:
        self.now = 0.0
        self.reads = 0
        self._cond = threading.Condition()

    def __call__(self) -> float:
        with self._cond:
            self.reads += 1
            self._cond.notify_all()
            return self.now

    def settled(self, since: int, timeout: float = 30.0) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: self.reads >= since + 2, timeout)


def test_a_request_after_a_quiet_spell_fits_at_once_and_the_rest_of_its_burst_once_more(
    examples, world
):
    clock = FakeClock()
    seen, starts = [], []

    def fake_compute(dataset, config, bounds):
        seen.append(dataset)
        starts.append(clock.now)
        return compute(dataset, config, bounds)

    service = FitService(debounce=0.5, processes=False, compute_fn=fake_compute, clock=clock)
    done = Recorder()
    started = threading.Event()
    jobs = [
        FitJob(
            examples.with_demonstrations(examples.demonstrations[: 4 + i]),
            FitConfig(**world.fit),
            world.bounds,
        )
        for i in range(5)
    ]
    try:
        service.submit("k", lambda: jobs[0], done, on_start=started.set)
        assert started.wait(30)
        for job in jobs[1:]:  # a burst while the first fits, at the same time on the clock
            service.submit("k", lambda job=job: job, done)
        assert done.event.wait(60)
        clock.settled(clock.reads)
        assert starts == [0.0]  # the burst waits out the debounce, however long the first took
        clock.now = 0.5
        assert service.wait_idle(30)
    finally:
        service.close()
    # The first request did not wait out the debounce; the four after it became one fit of the last.
    assert [len(d.demonstrations) for d in seen] == [4, 8]
    assert len(done.outcomes) == 2 and all(o.error is None for o in done.outcomes)
    assert starts == [0.0, 0.5]


def test_a_stream_of_requests_is_not_postponed_past_max_delay(examples, world):
    clock = FakeClock()
    starts: list[float] = []

    def timed(*args):
        starts.append(clock.now)
        return compute(*args)

    service = FitService(
        debounce=0.15, max_delay=0.4, processes=False, compute_fn=timed, clock=clock
    )
    done = Recorder()
    job = FitJob(examples, FitConfig(**world.fit), world.bounds)
    try:
        service.submit("k", lambda: job, done)  # quiet so far: fitted at once
        assert done.event.wait(60)
        for i in range(1, 21):  # then a request every 50 ms: each would re-arm the debounce
            clock.now = round(0.05 * i, 9)
            service.submit("k", lambda: job, done)
            clock.settled(clock.reads)
            if len(starts) == 2:
                break
        assert service.wait_idle(30)
    finally:
        service.close()
    # The stream's first request came at 0.05: its fit started max_delay after it, mid-stream.
    assert starts == [0.0, pytest.approx(0.05 + 0.4)]


def test_a_failed_fit_is_reported_and_the_service_keeps_working(examples, world):
    def failing(dataset, config, bounds):
        raise FitError("the safety program is infeasible", status="infeasible")

    service = FitService(debounce=0.0, processes=False, compute_fn=failing)
    done = Recorder()
    job = FitJob(examples, FitConfig(**world.fit), world.bounds)
    try:
        service.submit("k", lambda: job, done)
        assert service.wait_idle(10)
        assert done.outcomes[0].product is None
        assert "infeasible" in done.outcomes[0].error
        service._compute = lambda *a: compute(*a)
        service.submit("k", lambda: job, done)
        assert service.wait_idle(30)
        assert done.outcomes[1].product is not None
    finally:
        service.close()
    assert service.failures == 1 and service.fits == 1


def test_a_bug_in_a_fit_becomes_a_message(examples, world):
    service = FitService(debounce=0.0, processes=False, compute_fn=lambda *a: 1 / 0)
    done = Recorder()
    try:
        service.submit("k", lambda: FitJob(examples, FitConfig(), BOUNDS), done)
        assert service.wait_idle(10)
    finally:
        service.close()
    assert "ZeroDivisionError" in done.outcomes[0].error


class SolverPanic(BaseException):
    """What a panic in a Rust extension (pyo3's PanicException) looks like: not an Exception."""


def panic(*args: object) -> None:
    raise SolverPanic("the solver panicked")


def test_a_solver_panic_is_reported_and_the_fit_thread_keeps_serving(examples, world):
    service = FitService(debounce=0.0, processes=False, compute_fn=panic)
    done = Recorder()
    try:
        service.submit("k", lambda: FitJob(examples, FitConfig(), BOUNDS), done)
        assert service.wait_idle(10)
        service.submit("k", lambda: FitJob(examples, FitConfig(), BOUNDS), done)
        assert service.wait_idle(10)  # the thread is alive: the second request is served
    finally:
        service.close()
    assert [("SolverPanic" in (o.error or "")) for o in done.outcomes] == [True, True]


def test_nothing_to_fit_is_not_an_error():
    service = FitService(debounce=0.0, processes=False)
    done = Recorder()
    try:
        service.submit("k", lambda: None, done)
        assert service.wait_idle(10)
    finally:
        service.close()
    assert done.outcomes[0].product is None and done.outcomes[0].error is None


def _compute_noting_the_process(dataset, config, bounds):
    """:func:`compute`, leaving the id of the process it ran in where the test can read it."""
    Path(os.environ["CASL_TEST_FIT_PID"]).write_text(str(os.getpid()))
    return compute(dataset, config, bounds)


def test_fits_run_in_a_separate_process(examples, world, tmp_path, monkeypatch):
    where = tmp_path / "pid"
    monkeypatch.setenv("CASL_TEST_FIT_PID", str(where))  # the solver process inherits it
    service = FitService(debounce=0.0, processes=True, compute_fn=_compute_noting_the_process)
    done = Recorder()
    try:
        service.submit("k", lambda: FitJob(examples, FitConfig(**world.fit), world.bounds), done)
        assert service.wait_idle(120)
    finally:
        service.close()
    assert done.outcomes[0].product is not None, done.outcomes[0].error
    assert int(where.read_text()) != os.getpid()  # fitted in the solver process, not here


# ---- the shared profile state -------------------------------------------------------------


@pytest.fixture
def hub(tmp_path, world):
    store = Store(tmp_path / "casl.db")
    store.create_profile("alice")
    service = FitService(debounce=0.05, processes=False)
    yield ProfileHub(store.open_profile("alice"), service)
    service.close()
    store.close()


class Tab:
    def __init__(self) -> None:
        self.events: list[tuple[str, str]] = []

    def profile_changed(self, world: str, what: str) -> None:
        self.events.append((world, what))


def test_examples_fill_a_world_every_tab_hears_of_it_and_a_model_follows(hub, world):
    tabs = Tab(), Tab()
    hub.subscribe(1, tabs[0])
    hub.subscribe(2, tabs[1])
    n = hub.load_examples(world, scripted_dataset(world, n_runs=6, seed=2))
    assert n == 6
    assert hub.fits.wait_idle(60)
    for tab in tabs:
        assert ("paper", "runs") in tab.events and ("paper", "model") in tab.events
    view = hub.view("paper")
    assert len(view.runs) == 6 and [r.number for r in view.runs] == [1, 2, 3, 4, 5, 6]
    assert view.product is not None and view.n_fits == 1 and "fit 1" in view.status
    assert hub.store.models()[-1].run_ids == tuple(r.id for r in view.runs)
    with pytest.raises(InvalidConfig, match="empty world"):
        hub.load_examples(world, scripted_dataset(world, n_runs=2, seed=3))


def test_ratings_merge_and_set_labels(hub, world):
    hub.load_examples(world, scripted_dataset(world, n_runs=8, seed=2))
    successes = [r for r in hub.view("paper").runs if not r.failed]
    hub.rate(world, successes[0].id, 5)
    hub.rate(world, successes[1].id, 2)
    hub.set_comfortable_from(world, 3)
    ratings, comfortable = hub.ratings()
    assert ratings == {successes[0].id: 5, successes[1].id: 2} and comfortable == 3
    labels = {r.id: r.label for r in hub.view("paper").runs}
    assert labels[successes[1].id] == "semisafe" and labels[successes[0].id] == "safe"
    with pytest.raises(InvalidConfig, match="rating"):
        hub.rate(world, successes[0].id, 7)


def test_a_failed_refit_keeps_the_previous_model(hub, world):
    hub.load_examples(world, scripted_dataset(world, n_runs=6, seed=2))
    assert hub.fits.wait_idle(60)
    kept = hub.view("paper").product
    hub.fits._compute = lambda *a: (_ for _ in ()).throw(FitError("solver gave up", status="x"))
    hub.request_fit(world)
    assert hub.fits.wait_idle(10)
    view = hub.view("paper")
    assert view.product is kept
    assert view.status.startswith("fit failed: solver gave up; keeping the previous model")


def test_a_stored_model_of_the_same_runs_is_drawn_without_a_refit(hub, world, tmp_path):
    hub.load_examples(world, scripted_dataset(world, n_runs=6, seed=2))
    assert hub.fits.wait_idle(60)
    fresh = ProfileHub(hub.store, hub.fits)  # e.g. after a server restart
    fresh.ensure_model(world)
    view = fresh.view("paper")
    assert view.product is not None and view.product.result is None
    assert view.status.startswith("stored model")
    assert len(view.product.drawing.blamed) > 0  # credit recomputed from the stored model
    assert hub.fits.idle()


def test_a_world_never_driven_gets_the_profiles_margins_and_its_runs_world_keeps_its_floor(
    hub, world
):
    hub.load_examples(world, scripted_dataset(world, n_runs=6, seed=2))
    assert hub.fits.wait_idle(60)
    assert "margins" not in hub.view("paper").product.model.info  # its own world: the floor fit
    doorway = World.load("doorway")
    hub.ensure_model(doorway)  # the same runs' stored floor model is paper's, not doorway's
    assert hub.fits.wait_idle(120)
    product = hub.view("doorway").product
    assert product is not None and product.model.info["margins"]["learned_from"] == ["paper"]
    assert "h from your runs in paper" in hub.view("doorway").status
    assert product.drawing.zero.size > 0  # h = 0 round doorway's walls, from paper's runs
    drives = [x for x in product.suggestions if x.kind == "drive"]  # Suggest next run answers
    xmin, xmax, ymin, ymax = doorway.bounds
    assert drives and all(xmin < x.start.x < xmax and ymin < x.start.y < ymax for x in drives)

    hub.load_examples(doorway, scripted_dataset(doorway, n_runs=4, seed=2))
    assert hub.fits.wait_idle(120)
    assert hub.view("paper").product is None  # paper's h is the margins of both worlds now
    hub.ensure_model(world)
    assert hub.fits.wait_idle(120)
    margins = hub.view("paper").product  # the margins doorway stored, drawn on paper's floor
    assert sorted(margins.model.info["margins"]["learned_from"]) == ["doorway", "paper"]
    assert hub.view("paper").status.startswith("stored model")
    hub.request_fit(world)  # as Suggest next run does: a stored model carries no suggestions
    assert hub.fits.wait_idle(120)
    assert any(x.kind == "drive" for x in hub.view("paper").product.suggestions)


def test_importing_non_wheelchair_data_is_refused(hub, world, paper_data):
    with pytest.raises(InvalidConfig, match="unicycle"):
        hub.import_dataset(world, paper_data, source="paper")
    assert hub.store.runs() == []


# ---- escaping ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "shown"),
    [
        ("<script>alert(1)</script>", "&lt;script&gt;alert\\(1\\)&lt;/script&gt;"),
        ("x _y_ **z**", "x \\_y\\_ \\*\\*z\\*\\*"),
        ("a\n# b", "a \\# b"),
        ("it's", "it&#x27;s"),
        ("[link](javascript:x)", "\\[link\\]\\(javascript:x\\)"),
    ],
)
def test_md_escapes_html_and_markdown(text, shown):
    assert md(text) == shown


def test_without_a_solver_process_fits_run_in_the_worker_thread(examples, world):
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    class NoProcesses:
        def submit(self, *args, **kwargs):
            future: Future = Future()
            future.set_exception(BrokenProcessPool("cannot start a process here"))
            return future

    service = FitService(debounce=0.0, processes=True)
    service._executor = lambda: NoProcesses()
    service._warm()
    assert service._processes is False
    done = Recorder()
    try:
        service.submit("k", lambda: FitJob(examples, FitConfig(**world.fit), world.bounds), done)
        assert service.wait_idle(60)
    finally:
        service.close()
    assert done.outcomes[0].product is not None
