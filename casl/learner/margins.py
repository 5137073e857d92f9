"""The paper's program over the sensed clearance: one person's margins, from runs in any worlds.

With ``h(x) = min_k h_m(s_k)``, ``s_k = clip(d_W(p_k), low, cap)`` the clearance at the chair's
barrier points (:mod:`casl.core.margin_model`), every row of :mod:`casl.learner.program` keeps its
form and stays linear in ``theta``; only where it is read changes:

    minimise    theta' K theta + C sum_j w_j xi_j + C_c sum_f xi_f
    subject to  h_m(s_i) >= r                          rim of successful runs (their reward)
                h_m'(s_k) sdot_k + alpha h_m(s_k) >= gamma_dyn    semisafe runs (sdot = grad d . pdot)
                h_m(s_j) <= r_f + xi_j,  xi_j >= 0     leading rim of failed runs
                h_m(s_c) <= r_f + xi_c,  xi_c >= 0     each failed run's contact
                h_m(s_b) <= r_b + xi_b,  xi_b >= 0     (margin_too_close) where each semisafe
                                                        run came closest to anything
                h_m'(s_g) >= 0                          (margin_monotone) more room is never less safe

A run the person rated too close (``semisafe``) is, as the paper has it, safe: ``h >= r_b``
along it. It also says where it felt too close: at its closest approach ``h`` is at most
``r_b``, so the level sets between ``r_b`` and the safe runs' rewards (where the assist holds
the chair) lie between the clearances the person called too close and those they were
comfortable at. Without that upper bound the ramp from the crash to the comfortable clearances
is the norm's alone, and every person with the same crashes got the same margin. The barrier
condition (``dynamics_on``) is off by default here: on a run rated too close it would assert
that its approach was admissible, which is what the rating denies.

Each run is read in its own world (its ``world`` field, or its dataset's), so one fit takes a
person's runs from every world they drove. Credit assignment is the paper's: a failed run's
approach, at clearances a successful run kept, is exonerated; its last moments, closer than any
successful run came, are blamed. Merging (sampling-rate invariance) and the time-to-end weight
of failures are :mod:`casl.learner.rows`' on cells of ``merge x margin_width`` of clearance.

``unexplored`` fixes the bias: ``pessimistic`` (the wheelchair's default) pulls ``h_m`` below
zero at clearances no successful run kept, so the learned margin lies just inside the person's
closest comfortable approach, not halfway to the closest crash; ``optimistic`` the other way.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from casl.core.errors import InvalidConfig, InvalidDemonstration, InvalidWorld
from casl.core.kernel import Array
from casl.core.margin_model import _dpsi, _psi, clearance_and_gradient
from casl.data.demonstrations import Dataset, Demonstration, Label
from casl.data.world import World, list_worlds
from casl.learner.config import FitConfig
from casl.learner.program import stack_blocks
from casl.learner.rows import (
    Barrier,
    Rows,
    Samples,
    collect,
    contacts,
    merge_bounds,
    merge_dynamics,
)

CAP_LIMIT = 3.0  # [m] the default cap never exceeds this: beyond, a room is open floor
MONOTONE_PER_WIDTH = (
    8  # monotonicity checked this many times per width of clearance (4 let h dip by 1e-3)
)


@dataclass(frozen=True)
class Sensed:
    """Samples read through the clearance: ``s`` ``(k,)`` [m] clipped and ``sdot`` ``(k,)`` =
    ``grad d . pdot`` (0 where clipped), beside the floor samples they came from."""

    floor: Samples
    s: Array
    sdot: Array
    world: NDArray[np.int64]  # index into the program's world names

    def as_rows_input(self) -> Samples:
        """The samples with ``(s, 0)`` as their point and ``(sdot, 0)`` as their velocity, for
        :mod:`casl.learner.rows`' merging."""
        f = self.floor
        zero = np.zeros(len(self.s))
        return Samples(
            np.column_stack([self.s, zero]),
            np.column_stack([self.sdot, zero]),
            f.reward,
            f.run,
            f.sample,
            f.time_share,
        )


@dataclass(frozen=True)
class MarginProgram:
    """The margins program in Clarabel's form (``z = (theta, [bias], xi)``), as
    :class:`casl.learner.program.SafetyProgram` states the floor's."""

    P: sp.csc_matrix
    q: Array
    A: sp.csc_matrix
    b: Array
    config: FitConfig
    barrier: Barrier
    centers: Array  # (c,) clearance [m]
    width: float
    low: float
    cap: float
    bias: float | None
    world_names: tuple[str, ...]
    worlds: tuple[World, ...]
    lower: Rows
    dynamics_rows: Rows
    failures: Samples  # floor points of the failures' leading rim
    failure_world: NDArray[np.int64]
    failure_rows: Rows
    contact_points: Array
    contact_rewards: Array
    contact_world: NDArray[np.int64]
    closest: Array  # (b,) clearance where each semisafe run came closest (margin_too_close)
    n_samples: int
    build_time: float

    @property
    def sigma(self) -> float:
        return self.width

    @property
    def n_theta(self) -> int:
        return len(self.centers)

    @property
    def n_xi(self) -> int:
        return len(self.failure_rows) + len(self.contact_points) + len(self.closest)

    @property
    def n_constraints(self) -> int:
        return self.A.shape[0] - self.n_xi


def run_world(demo: Demonstration, dataset: Dataset) -> str | None:
    """The world a run was driven in: its own ``world`` field, else its dataset's."""
    named = (demo.model_extra or {}).get("world") or (dataset.model_extra or {}).get("world")
    return named if isinstance(named, str) else None


def resolve_worlds(
    dataset: Dataset, worlds: Mapping[str, World] | Sequence[World] | None = None
) -> dict[str, World]:
    """Every world the dataset's runs name, from ``worlds`` (by name) or the bundled ones."""
    given = dict(worlds) if isinstance(worlds, Mapping) else {w.name: w for w in (worlds or ())}
    found: dict[str, World] = {}
    bundled = set(list_worlds())
    for demo in dataset.demonstrations:
        name = run_world(demo, dataset)
        if name is None:
            raise InvalidDemonstration(
                "names no world: a margins fit reads the clearance from the geometry of the "
                "world each run was driven in (set the dataset's or the run's 'world')",
                demonstration=demo.id,
                field="world",
            )
        if name in found:
            continue
        if name in given:
            found[name] = given[name]
        elif name in bundled:
            found[name] = World.load(name)
        else:
            raise InvalidWorld(
                f"run {demo.id!r} was driven in world {name!r}, which is no bundled world "
                f"({', '.join(sorted(bundled))}); pass its world file",
                world=name,
            )
    return found


def combine(datasets: Sequence[Dataset]) -> Dataset:
    """One dataset of several (e.g. one file per world), each run keeping its world; ids that
    clash across files get their world as a prefix (``doorway/run-1``)."""
    if not datasets:
        raise InvalidDemonstration("no datasets to combine", field="demonstrations")
    first = datasets[0]
    if len(datasets) == 1:
        return first
    for other in datasets[1:]:
        if (other.dynamics, other.dynamics_params) != (first.dynamics, first.dynamics_params):
            raise InvalidConfig(
                f"the datasets are of different robots: {first.dynamics} {first.dynamics_params} "
                f"and {other.dynamics} {other.dynamics_params}"
            )
    seen: dict[str, int] = {}
    for ds in datasets:
        for d in ds.demonstrations:
            seen[d.id] = seen.get(d.id, 0) + 1
    demos = []
    for ds in datasets:
        for d in ds.demonstrations:
            world = run_world(d, ds)
            extra = {"world": world} if world is not None else {}
            new_id = f"{world}/{d.id}" if seen[d.id] > 1 and world else d.id
            demos.append(d.model_copy(update={"id": new_id, **extra}))
    return Dataset.model_validate(
        {
            "dynamics": first.dynamics,
            "dynamics_params": first.dynamics_params,
            "dt": first.dt,
            "demonstrations": demos,
            "worlds": sorted({run_world(d, first) or "" for d in demos} - {""}),
        }
    )


def sense(
    samples: Samples,
    run_worlds: NDArray[np.int64],
    worlds: Sequence[World],
    low: float,
    cap: float | None,
) -> Sensed:
    """The clearance at each sample's point in its run's world (``cap`` None: no upper clip)."""
    k = len(samples)
    d = np.zeros(k)
    g = np.zeros((k, 2))
    world = run_worlds[samples.run] if k else np.zeros(0, np.int64)
    for w in np.unique(world).tolist():
        m = world == w
        d[m], g[m] = clearance_and_gradient(worlds[w], samples.points[m])
    hi = np.inf if cap is None else cap
    s = np.clip(d, low, hi)
    inside = (d > low) & (d < hi)
    sdot = np.where(inside, np.einsum("ki,ki->k", g, samples.velocity), 0.0)
    return Sensed(samples, s, sdot, world)


def _away_from_start(samples: Samples, demos: Sequence[Demonstration], zone: float) -> Samples:
    """The samples taken once their run's chair was ``zone`` [m] from where it started."""
    if zone <= 0 or len(samples) == 0:
        return samples
    away = [np.hypot(*(d.states[:, :2] - d.states[0, :2]).T) >= zone for d in demos]
    offsets = np.cumsum([0] + [len(a) for a in away[:-1]])
    flat = np.concatenate(away)
    return samples.where(flat[offsets[samples.run] + samples.sample])


def _closest(ok: Sensed, demos: Sequence[Demonstration]) -> tuple[Array, Array]:
    """``(s, r_b)`` of each semisafe run among ``demos`` (the successful runs ``ok`` was read
    from, in order): its least clearance over samples and rim points, and its reward."""
    semi = np.array([d.label == "semisafe" for d in demos], dtype=bool)
    if not semi.any() or len(ok.s) == 0:
        return np.zeros(0), np.zeros(0)
    least = np.full(len(demos), np.inf)
    np.minimum.at(least, ok.floor.run, ok.s)
    runs = np.flatnonzero(semi & np.isfinite(least))
    return least[runs], np.array([demos[i].reward for i in runs])


def build_margin_program(
    dataset: Dataset,
    config: FitConfig,
    *,
    worlds: Mapping[str, World] | Sequence[World] | None = None,
) -> MarginProgram:
    """Assemble the program of the module docstring (no loop over samples)."""
    cfg = config
    t0 = time.perf_counter()
    if not dataset.demonstrations:
        raise InvalidDemonstration(
            "the dataset has no demonstrations to learn from", field="demonstrations"
        )
    if dataset.dynamics != "unicycle" or cfg.barrier != "footprint":
        raise InvalidConfig(
            "space='margins' reads the clearance at the rim of the wheelchair's footprint: it "
            "needs unicycle runs and barrier='footprint' (use space='floor' otherwise)"
        )
    by_name = resolve_worlds(dataset, worlds)
    names = tuple(sorted(by_name))
    world_list = tuple(by_name[n] for n in names)
    index = {n: i for i, n in enumerate(names)}
    barrier = Barrier.of(dataset, cfg)

    def worlds_of(labels: tuple[Label, ...]) -> NDArray[np.int64]:
        demos = [d for d in dataset.demonstrations if d.label in labels]
        return np.array([index[run_world(d, dataset) or ""] for d in demos], dtype=np.int64)

    successful: tuple[Label, ...] = ("safe", "semisafe")
    # No goal ends (casl.learner.rows.goal_ends): the floor ahead of where a run stopped is no
    # clearance the person kept, and in clearance the goal needs no vouching of its own.
    floor_ok = _away_from_start(
        collect(dataset, barrier, successful),
        [d for d in dataset.demonstrations if d.label in successful],
        cfg.margin_start_zone,
    )
    low = cfg.margin_low
    raw = sense(floor_ok, worlds_of(successful), world_list, low, None)
    cap = cfg.margin_cap
    if cap is None:
        kept = float(np.max(raw.s)) if len(raw.s) else 1.0
        cap = min(CAP_LIMIT, max(kept, low + 8 * cfg.margin_width))
    cap = max(cap, low + 4 * cfg.margin_width)
    ok = sense(floor_ok, worlds_of(successful), world_list, low, cap)
    floor_failed = collect(dataset, barrier, ("failure",), leading_only=True)
    failed_worlds = worlds_of(("failure",))
    failed = sense(floor_failed, failed_worlds, world_list, low, cap)
    close_s, close_reward = _closest(
        ok, [d for d in dataset.demonstrations if d.label in successful]
    )
    if not cfg.margin_too_close:
        close_s, close_reward = close_s[:0], close_reward[:0]
    contact_points, contact_rewards = contacts(dataset, barrier)
    contact_world = failed_worlds
    contact_s = np.zeros(len(contact_points))
    for w in np.unique(contact_world).tolist():
        m = contact_world == w
        contact_s[m] = np.clip(world_list[w].clearance(contact_points[m]), low, cap)

    w = cfg.margin_width
    # Centres reach past both clips, so that h_m can be flat (and monotone) right up to them.
    step = w * cfg.center_spacing
    centers = np.arange(low - 2 * w, cap + 3 * w + 0.5 * step, step)
    cell = cfg.merge * w
    lower = merge_bounds(ok.as_rows_input(), cell, upper=False)
    upper = merge_bounds(
        failed.as_rows_input(), cell, upper=True, time_weight=cfg.failure_time_weight
    )
    dyn_labels: dict[str, tuple[Label, ...]] = {
        "semisafe": ("semisafe",),
        "successful": ("safe", "semisafe"),
        "none": (),
    }
    labels = dyn_labels[cfg.dynamics_on]
    dyn = sense(collect(dataset, barrier, labels), worlds_of(labels), world_list, low, cap)
    dynamics_rows = merge_dynamics(dyn.as_rows_input(), cell)
    grid = np.linspace(low, cap, max(2, int(np.ceil((cap - low) / w * MONOTONE_PER_WIDTH)) + 1))

    c, m, f, nc = len(centers), len(upper), len(contact_points), len(close_s)
    n_xi = m + f + nc
    fixed_bias = None
    if cfg.unexplored != "fitted":
        fixed_bias = cfg.unexplored_margin * (1.0 if cfg.unexplored == "optimistic" else -1.0)
    b0 = fixed_bias or 0.0

    def psi(s: Array) -> sp.csr_matrix:
        return sp.csr_matrix(_psi(s, centers, w)) if len(s) else sp.csr_matrix((0, c))

    lie_s, lie_v = dynamics_rows.points[:, 0], dynamics_rows.velocity[:, 0]
    lie = (
        sp.csr_matrix(
            _dpsi(lie_s, centers, w) * lie_v[:, None] + cfg.alpha * _psi(lie_s, centers, w)
        )
        if len(lie_s)
        else sp.csr_matrix((0, c))
    )
    mono = sp.csr_matrix(-_dpsi(grid, centers, w)) if cfg.margin_monotone else sp.csr_matrix((0, c))
    slack_upper = sp.hstack([-sp.eye(m), sp.csr_matrix((m, f + nc))])
    slack_contact = sp.hstack([sp.csr_matrix((f, m)), -sp.eye(f), sp.csr_matrix((f, nc))])
    slack_close = sp.hstack([sp.csr_matrix((nc, m + f)), -sp.eye(nc)])
    blocks = [
        (-psi(lower.points[:, 0]), -1.0, None, -(lower.reward - b0)),
        (-lie, -cfg.alpha, None, -(cfg.gamma_dyn - cfg.alpha * b0) * np.ones(lie.shape[0])),
        (mono, 0.0, None, np.zeros(mono.shape[0])),
        (psi(upper.points[:, 0]), 1.0, slack_upper, upper.reward - b0),
        (psi(contact_s), 1.0, slack_contact, contact_rewards - b0),
        (psi(close_s), 1.0, slack_close, close_reward - b0),
        (sp.csr_matrix((n_xi, c)), 0.0, -sp.eye(n_xi), np.zeros(n_xi)),
    ]
    A, b = stack_blocks(blocks, fixed_bias is None, n_xi)
    nb = 0 if fixed_bias is not None else 1
    gram = _psi(centers, centers, w) + 1e-8 * np.eye(c)
    gram_block = gram if cfg.norm == "rkhs" else np.eye(c)
    P = sp.block_diag([2.0 * sp.csc_matrix(gram_block), sp.csc_matrix((nb + n_xi, nb + n_xi))])
    weights = np.concatenate(
        [cfg.C * upper.weight, np.full(f, cfg.C * cfg.contact_penalty), np.full(nc, cfg.C)]
    )
    return MarginProgram(
        P=sp.triu(P, format="csc"),
        q=np.concatenate([np.zeros(c + nb), weights]),
        A=A,
        b=b,
        config=cfg,
        barrier=barrier,
        centers=centers,
        width=w,
        low=low,
        cap=cap,
        bias=fixed_bias,
        world_names=names,
        worlds=world_list,
        lower=lower,
        dynamics_rows=dynamics_rows,
        failures=floor_failed,
        failure_world=failed.world,
        failure_rows=upper,
        contact_points=contact_points,
        contact_rewards=contact_rewards,
        contact_world=contact_world,
        closest=close_s,
        n_samples=sum(len(d) for d in dataset.demonstrations),
        build_time=time.perf_counter() - t0,
    )


__all__ = [
    "MarginProgram",
    "build_margin_program",
    "combine",
    "resolve_worlds",
    "run_world",
]
