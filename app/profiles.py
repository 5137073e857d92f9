"""One open profile, shared by every browser tab that opened it.

A :class:`ProfileHub` wraps the profile's :class:`casl.storage.ProfileStore` and keeps, per world,
what the tabs draw: the runs with the labels and rewards the fit sees, their trajectories, the
latest model and its drawing, and the fit status. Every change (a run stored, a rating, an
import) goes through the hub, which stores it, reloads the world's view from storage and tells
each subscribed tab, so two tabs on one profile show the same runs and the same h. Refits are
asked of the :class:`app.fitting.FitService`; nothing here runs on viser's callback pool unless
the caller put it there, and nothing here touches viser.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from app.fitting import (
    FitJob,
    FitOutcome,
    FitProduct,
    FitService,
    barrier_points,
    draw_model,
    draw_uncertainty,
    flips_between,
)
from casl.core.errors import CaslError, InvalidConfig
from casl.core.margin_model import AnyModel, MarginModel, on_floor
from casl.core.model import SafetyModel
from casl.data.demonstrations import Dataset
from casl.data.rewards import RATINGS, Answer, compare_in_order
from casl.data.world import World
from casl.learner import credit_of, fit_config_for
from casl.storage import ProfileStore, StoredRun
from casl.storage.ranking import fine_order, first_comfortable, order_of, shown_ratings

log = logging.getLogger(__name__)


class Subscriber(Protocol):
    def profile_changed(self, world: str, what: str) -> None:
        """``what``: ``"runs"`` (runs, labels, rewards), ``"model"`` (a new drawing) or
        ``"status"``."""


@dataclass(frozen=True)
class RunView:
    """One run as the tabs list and draw it."""

    number: int  # 1-based, per profile and world, in the order recorded
    run: StoredRun
    label: str
    reward: float
    states: np.ndarray  # (k, 3)

    @property
    def id(self) -> int:
        return self.run.id

    @property
    def failed(self) -> bool:
        return self.run.failed

    @property
    def duration(self) -> float:
        return (len(self.states) - 1) * self.run.dt

    @property
    def rating(self) -> int | None:
        return self.run.rating


@dataclass
class WorldView:
    """What the tabs show of one world of the profile."""

    runs: list[RunView] = field(default_factory=list)
    product: FitProduct | None = None
    status: str = "no model yet: record a run"
    fitting: bool = False
    error: str | None = None
    last_latency: float | None = None  # [s] request -> drawing of the last successful refit
    n_fits: int = 0  # successful refits since the hub opened this world
    loaded: bool = False

    @property
    def n_failed(self) -> int:
        return sum(r.failed for r in self.runs)


class ProfileHub:
    """The shared state of one open profile (see the module docstring). Thread-safe."""

    def __init__(self, store: ProfileStore, fits: FitService):
        self.store = store
        self.fits = fits
        self.id = store.id
        self.name = store.name
        self._lock = threading.RLock()
        self._worlds: dict[str, WorldView] = {}
        self._subscribers: dict[int, Subscriber] = {}
        self._write_lock = threading.Lock()  # one change at a time: ratings merge read-modify-write

    # -- subscribers ----------------------------------------------------------------------

    def subscribe(self, key: int, subscriber: Subscriber) -> None:
        with self._lock:
            self._subscribers[key] = subscriber

    def unsubscribe(self, key: int) -> None:
        with self._lock:
            self._subscribers.pop(key, None)

    @property
    def n_subscribers(self) -> int:
        with self._lock:
            return len(self._subscribers)

    def _notify(self, world: str, what: str) -> None:
        with self._lock:
            subscribers = list(self._subscribers.values())
        for s in subscribers:
            try:
                s.profile_changed(world, what)
            except Exception:  # one broken tab must not stop the others
                log.exception("tab update failed")

    # -- reading --------------------------------------------------------------------------

    def view(self, world: str) -> WorldView:
        """The world's view (loaded from storage on first use; call off the callback pool)."""
        with self._lock:
            view = self._worlds.get(world)
            if view is not None and view.loaded:
                return view
        self.reload(world)
        with self._lock:
            return self._worlds[world]

    def reload(self, world: str) -> WorldView:
        """Read the world's runs, labels, rewards and trajectories again from storage."""
        runs = self.store.runs(world)
        dataset = self.store.dataset(world) if runs else None
        by_name = {d.id: d for d in dataset.demonstrations} if dataset is not None else {}
        views = []
        for number, run in enumerate(runs, start=1):
            demo = by_name.get(run.name)
            if demo is None:  # a stopped run nobody rated: shown, not fitted
                states = self.store.samples(run.id)[0]
                views.append(RunView(number, run, "unused", float("nan"), np.asarray(states)))
                continue
            views.append(
                RunView(number, run, demo.label, float(demo.reward), np.asarray(demo.states))
            )
        with self._lock:
            view = self._worlds.setdefault(world, WorldView())
            view.runs = views
            view.loaded = True
            return view

    def run_view(self, world: str, run_id: int) -> RunView | None:
        return next((r for r in self.view(world).runs if r.id == run_id), None)

    def ratings(self) -> tuple[dict[int, int], int]:
        """The user's ratings (all worlds) and the rating they are comfortable from (1: all)."""
        return shown_ratings(self.store.ranking())

    # -- changes --------------------------------------------------------------------------

    def add_run(
        self,
        world: World,
        states: np.ndarray,
        controls: np.ndarray,
        *,
        outcome: str,
        dt: float,
        clearance: float,
        session_id: int | None,
        assist: bool,
        dynamics_params: dict[str, Any],
        metadata: dict[str, Any] | None = None,
    ) -> StoredRun:
        """Store a finished run of the chair, refresh every tab and refit."""
        with self._write_lock:
            stored = self.store.add_run(
                (states, controls),
                outcome=outcome,
                dt=dt,
                session_id=session_id,
                world=world.name,
                assist=assist,
                clearance=clearance,
                dynamics="unicycle",
                dynamics_params=dynamics_params,
                metadata=metadata,
            )
        self._changed(world)
        return stored

    def rate(self, world: World, run_id: int, rating: int) -> None:
        """Rate one run as :meth:`casl.storage.ProfileStore.rate` does (``casl runs rate`` too)."""
        if rating not in RATINGS:
            raise InvalidConfig(f"a rating is one of {RATINGS}, got {rating!r}")
        with self._write_lock:
            self.store.rate(run_id, rating)
        self._changed(world)

    def set_comfortable_from(self, world: World, rating: int) -> None:
        if rating not in RATINGS:
            raise InvalidConfig(f"the comfort threshold is one of {RATINGS}, got {rating!r}")
        with self._write_lock:
            ranking = self.store.ranking()
            ratings, _ = shown_ratings(ranking)
            self.store.set_ratings(ratings, rating, order=fine_order(ranking))
        self._changed(world)

    def compare(self, world: World, a: int, b: int, answer: Answer) -> None:
        """The answer to "which felt safer, run ``a`` or run ``b``?" (:func:`casl.data.rewards.
        compare_in_order`; ``about the same`` is a tie), recorded in the ranking history. With
        ratings in force it orders runs within their rating (their rewards move by less than a
        quarter step, :func:`casl.rating_rewards`); a script's order changes as an order, groups
        entirely below the comfort threshold staying too close."""
        with self._write_lock:
            ranking = self.store.ranking()
            ratings, comfortable = shown_ratings(ranking)
            for run_id in (a, b):
                if run_id not in ratings:
                    raise InvalidConfig(f"rate run {run_id} first: only rated runs are compared")
            if ranking.kind == "order":
                groups, close = order_of(ranking)
                order = compare_in_order(groups, a, b, answer)
                self.store.set_ranking(order, first_comfortable(order, close))
            elif ratings[a] != ratings[b]:
                raise InvalidConfig(
                    f"runs {a} and {b} are rated {ratings[a]} and {ratings[b]}: the ratings say "
                    "which felt safer already (change a rating instead)"
                )
            else:
                order = compare_in_order([list(g) for g in ranking.order], a, b, answer)
                self.store.set_ratings(ratings, comfortable, order=order)
        self._changed(world)

    def end_session(self, storage_session: int) -> None:
        """Mark a storage session ended (a failure is logged: it only dates the session)."""
        try:
            self.store.end_session(storage_session)
        except CaslError:
            log.warning("could not end storage session %s", storage_session)

    def delete_run(self, world: World, run_id: int) -> None:
        """Delete one run of the profile (recorded in the ranking history), refresh and refit."""
        with self._write_lock:
            self.store.delete_run(run_id)
        self._changed(world)

    def import_dataset(self, world: World, dataset: Dataset, *, source: str) -> int:
        """Import every run of ``dataset`` (all or nothing, dynamics checked against the runs
        already in each world, in the same transaction: :meth:`ProfileStore.import_dataset`).
        Runs without a world get the dataset's ``world``, else ``world``. Returns how many runs
        of ``world`` were imported."""
        if dataset.dynamics != "unicycle":
            raise InvalidConfig(
                f"this dataset was recorded with {dataset.dynamics!r} dynamics; the wheelchair "
                "worlds need 'unicycle' runs (export one from this app, or use casl import for others)"
            )
        default = str((dataset.model_extra or {}).get("world") or world.name)
        demos = [
            d if (d.model_extra or {}).get("world") else d.model_copy(update={"world": default})
            for d in dataset.demonstrations
        ]
        if not demos:
            raise InvalidConfig("the dataset holds no runs; nothing was imported")
        with self._write_lock:
            self.store.import_dataset(dataset.with_demonstrations(demos), source=source)
        worlds = {str((d.model_extra or {})["world"]) for d in demos}
        for name in worlds:
            with self._lock:
                known = name in self._worlds
            if known or name == world.name:
                self._changed(world if name == world.name else World.load(name))
        return sum((d.model_extra or {})["world"] == world.name for d in demos)

    def load_examples(self, world: World, dataset: Dataset) -> int:
        """Fill an empty world of the profile with scripted runs (refused if it holds runs)."""
        if self.store.runs(world.name):
            raise InvalidConfig(
                f"example runs only fill an empty world; this profile has runs in {world.name!r}"
            )
        demos = [
            d.model_copy(
                update={
                    "id": f"example-{world.name}-{i + 1:02d}",
                    "world": world.name,
                    "clearance": d.metadata.get("min_clearance"),
                }
            )
            for i, d in enumerate(dataset.demonstrations)
        ]
        with self._write_lock:
            self.store.import_dataset(dataset.with_demonstrations(demos), source="example runs")
        self._changed(world)
        return len(demos)

    def _changed(self, world: World) -> None:
        self.reload(world.name)
        self._notify(world.name, "runs")
        with self._lock:  # every other world's h is the profile's margins, which just changed
            for name, view in self._worlds.items():
                if name != world.name and not view.fitting:
                    view.product = None
        self.request_fit(world)

    # -- models ---------------------------------------------------------------------------

    def margins(self, world: World) -> bool:
        """Whether ``h`` here is the profile's margins, learned from its runs in every world
        (``space="margins"``, docs/margins.md), rather than a model of this floor's runs: when
        the profile has runs in another world. So a world never driven has ``h`` from the first
        moment, and once runs span worlds every world reads the one model of them all (the
        settings rule's for runs of several worlds). A profile's only world keeps its floor fit."""
        worlds = {r.world for r in self.store.runs()} - {None}
        return bool(worlds - {world.name})

    def ensure_model(self, world: World) -> None:
        """On opening a world: draw the stored model of exactly these runs, or refit. With the
        profile's margins, a world it never drove has ``h`` from its runs elsewhere."""
        view = self.view(world.name)
        margins = self.margins(world)
        if view.product is not None or view.fitting:
            return
        if margins:
            ids = set(self.store.dataset_with_run_ids()[1])
        else:
            ids = {r.id for r in view.runs}
        if not ids:
            return
        stored = self._stored_model(ids, "margins" if margins else "floor")
        if stored is None:
            self.request_fit(world)
            return
        model, info = stored
        floor = on_floor(model, world)
        if isinstance(model, MarginModel):
            info += f", {model.describe_origin()}"
        product = self._draw(floor, world, view, self.store.dataset(world.name), hatch=not margins)
        with self._lock:
            view.product = product
            view.status = f"stored model ({info})"
        self._notify(world.name, "model")

    def _stored_model(self, run_ids: set[int], space: str) -> tuple[AnyModel, str] | None:
        """The latest stored model of exactly ``run_ids`` in ``space``: the same runs have a
        floor model in their own world and a margins model where the profile never drove."""
        for stored in reversed(self.store.models()):
            if set(stored.run_ids) == run_ids and stored.config.get("space", "floor") == space:
                return self.store.model(
                    stored.id
                ), f"{stored.n_samples or 0} samples, {stored.n_centers} centres"
        return None

    @staticmethod
    def _draw(
        model: SafetyModel, world: World, view: WorldView, dataset: Dataset, *, hatch: bool = True
    ) -> FitProduct:
        t0 = time.perf_counter()
        fitted = [r for r in view.runs if r.label != "unused"]
        drawing = draw_model(
            model,
            world.bounds,
            [r.label for r in fitted],
            [r.reward for r in fitted],
            samples=barrier_points(model, [r.states for r in fitted]) if hatch else None,
            failures=barrier_points(model, [r.states for r in fitted if r.failed]),
        )
        if dataset.demonstrations and hatch:
            drawing = replace(drawing, uncertainty=draw_uncertainty(model, dataset, world.bounds))
        if any(r.failed for r in view.runs):  # credit of a stored model: what it puts in {h < 0}
            credit = credit_of(model, dataset)
            drawing = replace(
                drawing,
                blamed=credit.points[credit.blamed],
                exonerated=credit.points[credit.exonerated],
            )
        return FitProduct(None, model, drawing, 0.0, time.perf_counter() - t0)

    def request_fit(
        self, world: World, on_outcome: Callable[[FitOutcome], None] | None = None
    ) -> None:
        key = (self.id, world.name)

        def load() -> FitJob | None:
            margins = self.margins(world)
            dataset, run_ids = self.store.dataset_with_run_ids(None if margins else world.name)
            if not dataset.demonstrations:
                return None
            named = Dataset.model_validate(  # the world's name rides along, for the suggestions
                {
                    **dataset.model_dump(exclude={"demonstrations"}),
                    "world": world.name,
                    "demonstrations": dataset.demonstrations,
                }
            )
            chosen = fit_config_for(
                dataset, world, {"space": "margins"} if margins else None, service=True
            )
            return FitJob(named, chosen.config, world.bounds, context=run_ids)

        def started() -> None:
            with self._lock:
                view = self._worlds.setdefault(world.name, WorldView())
                view.fitting = True
            self._notify(world.name, "status")

        def done(outcome: FitOutcome) -> None:
            with self._lock:
                view = self._worlds.setdefault(world.name, WorldView())
                view.fitting = self.fits.pending(key)
            if outcome.product is not None and outcome.job is not None:
                product = outcome.product
                result = product.result
                try:
                    self.store.save_model(
                        result if result is not None else product.model,
                        run_ids=outcome.job.context,
                        world=world.name,
                    )
                except CaslError as exc:
                    log.warning("could not store the model of %s: %s", self.name, exc)
                with self._lock:
                    previous = view.product
                if previous is not None:  # outline what the refit turned over
                    flips = flips_between(previous, product, world.bounds)
                    product = replace(product, drawing=replace(product.drawing, flipped=flips))
                with self._lock:
                    view.product = product
                    view.error = None
                    view.last_latency = outcome.latency
                    n_samples = result.n_samples if result is not None else 0
                    view.n_fits += 1
                    view.status = (
                        f"fit {view.n_fits} in {product.fit_time:.2f} s: {n_samples} "
                        f"samples, {result.n_centers if result else 0} centres"
                    )
                    if result is not None and isinstance(result.model, MarginModel):
                        view.status += f", h {result.model.describe_origin()}"
                self._notify(world.name, "model")
            elif outcome.error is not None:
                with self._lock:
                    view.error = outcome.error
                    kept = (
                        "keeping the previous model" if view.product is not None else "no model yet"
                    )
                    view.status = f"fit failed: {outcome.error}; {kept}"
                self._notify(world.name, "status")
            else:
                with self._lock:
                    view.product = None
                    view.status = "no model yet: record a run"
                self._notify(world.name, "model")
            if on_outcome is not None:
                on_outcome(outcome)

        self.fits.submit(key, load, done, started)


__all__ = ["RATINGS", "ProfileHub", "RunView", "Subscriber", "WorldView"]
