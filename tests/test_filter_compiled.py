"""The compiled filter step (casl.filter._step) against the Python step it stands in for."""

import copy
import dataclasses
import math
import pickle

import numpy as np
import pytest

import casl
from casl.core.backends import PUREPYTHON
from casl.core.barrier import BarrierPoints
from casl.core.dynamics import Unicycle
from casl.core.errors import BackendUnavailable
from casl.core.kernel import lattice_centers
from casl.core.model import SafetyModel
from casl.filter import FilterConfig, SafetyFilter, available_backends, compiled, solve

UNICYCLE = Unicycle()
needs_compiled = pytest.mark.skipif(
    not compiled.AVAILABLE,
    reason="no compiled filter step here (CASL_PUREPYTHON=1, or built without a C compiler)",
)


def lattice_model(seed=0, sigma=0.3, *, lookahead_only=False):
    """Centres on the learner's lattice over a random walk, random weights: the compiled path;
    ``h`` on the footprint (``casl.model/v2``) or on the one look-ahead point (``v1``)."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.12, (300, 2)), axis=0) + 2.0
    centres = lattice_centers(walk, sigma)
    points = (
        {"dynamics_params": {"lookahead": 0.3}}
        if lookahead_only
        else {"barrier": BarrierPoints.footprint(UNICYCLE, 8)}
    )
    return SafetyModel(
        sigma=sigma,
        centers=centres,
        theta=rng.normal(0.0, 1.5, len(centres)),
        bias=0.3,
        dynamics="unicycle",
        **points,
    )


MODELS = ["lattice", "look-ahead", "fitted", "margins"]


def margins_model():
    """The lattice model marked as a margins model drawn on a floor: below its level the
    filter creeps on (FilterConfig.creep_speed), a rule the compiled step has too."""
    m = lattice_model()
    return dataclasses.replace(m, info={**m.info, "margins": {"world": "random"}})


def model_of(which, fitted):
    return {
        "lattice": lattice_model,
        "look-ahead": lambda: lattice_model(lookahead_only=True),
        "fitted": lambda: fitted,
        "margins": margins_model,
    }[which]()


@pytest.fixture(scope="module")
def fitted():
    """The default fit of a bundled world's scripted runs: the model the app's assist reads."""
    world = casl.World.load("doorway")
    return casl.fit(casl.scripted_dataset(world, n_runs=12, seed=0)).model


def python_twin(f: SafetyFilter) -> SafetyFilter:
    """The same filter with its step in Python (the reference the compiled step stands in for)."""
    return SafetyFilter(f.model, config=f.config, backend="python")


def assert_twins_agree(f: SafetyFilter, py: SafetyFilter, xs, us) -> None:
    """``f`` (compiled) and ``py`` (its Python twin) give the same step at each ``(x, u)``, every
    other one in a random narrower box: the same input to 1e-9 where feasible, else the same
    violation to a thousandth."""
    rng = np.random.default_rng(3)
    for i, (x, u) in enumerate(zip(xs, us, strict=True)):
        box = (None, None) if i % 2 else np.sort(rng.uniform(f.u_min, f.u_max, (2, 2)), axis=0)
        a = f.filter(x, u, u_min=box[0], u_max=box[1])
        b = py.filter(x, u, u_min=box[0], u_max=box[1])
        assert (a.active, a.feasible) == (b.active, b.feasible)
        assert a.h == pytest.approx(b.h, abs=1e-12)
        if a.feasible:
            np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)
        else:
            assert a.violation == pytest.approx(b.violation, abs=1e-3 * (1 + b.violation))


def random_steps(model, n, seed):
    """States over the centres and a metre beyond, any heading (some beyond +-pi), and commands
    over the whole box (more rows bind and more steps are infeasible than while driving)."""
    rng = np.random.default_rng(seed)
    lo, hi = model.centers.min(axis=0) - 1.0, model.centers.max(axis=0) + 1.0
    f = SafetyFilter(model)
    xs = np.column_stack([rng.uniform(lo, hi, (n, 2)), rng.uniform(-7.0, 7.0, n)])
    us = rng.uniform(f.u_min, f.u_max, (n, 2))
    return xs, us


@pytest.mark.skipif(PUREPYTHON, reason="CASL_PUREPYTHON=1: pure Python on purpose")
def test_the_installed_package_has_the_compiled_step(fitted):
    """`pip install` builds casl/filter/_step.c; without it the filter falls back to Python and
    is several times slower, so an installation that lost it must not pass unnoticed."""
    assert compiled.AVAILABLE
    assert SafetyFilter(fitted).compiled
    assert SafetyFilter(lattice_model()).compiled
    assert SafetyFilter(lattice_model(lookahead_only=True)).compiled


@needs_compiled
@pytest.mark.parametrize("which", MODELS)
def test_the_compiled_rows_equal_the_python_rows_to_rounding(which, fitted):
    model = model_of(which, fitted)
    f = SafetyFilter(model)
    py = python_twin(f)
    xs, _ = random_steps(model, 400, seed=1)
    for x in xs:
        rows = np.array(f._compiled.rows(*x.tolist())).reshape(-1, 3)
        table, _ = py._footprint_table(x)
        np.testing.assert_allclose(rows, np.array(table), rtol=1e-11, atol=1e-11)


@needs_compiled
@pytest.mark.parametrize("below", ["hold", "climb"])
@pytest.mark.parametrize("which", MODELS)
def test_the_compiled_qp_is_the_python_qp_on_the_same_rows(which, below, fitted, monkeypatch):
    """Fed the compiled step's rows, the Python step returns the same input, violation and flags
    bit for bit: the exact QP is ported operation for operation, infeasible steps included, under
    either rule below the level (``FilterConfig.below_level``; with "hold", the inputs that do not
    drive forward under the rear rows only, too)."""
    model = model_of(which, fitted)
    f = SafetyFilter(model, config=FilterConfig(below_level=below))
    py = python_twin(f)
    rng = np.random.default_rng(5)
    xs, us = random_steps(model, 1500, seed=2)
    kinds = {"met": 0, "moved": 0, "infeasible": 0}
    if below == "hold":
        kinds["not forward"] = 0
    for i, (x, u) in enumerate(zip(xs, us, strict=True)):
        lo, hi = f._box_lists if i % 2 else np.sort(rng.uniform(f.u_min, f.u_max, (2, 2)), 0)
        lo, hi = list(lo), list(hi)
        rows = np.array(f._compiled.rows(*x.tolist())).reshape(-1, 3).tolist()
        rear = py._sectors.at(float(x[2])).kinds
        monkeypatch.setattr(py, "_footprint_table", lambda _x, r=rows, q=rear: (r, q))
        u_py, violation, active, feasible, low = py._footprint_step(x, lo, hi, u.tolist())
        u0, u1, c_violation, c_active, c_feasible, c_low = f._compiled.step(
            *x.tolist(), lo[0], lo[1], hi[0], hi[1], *u.tolist()
        )
        assert (u0, u1, c_violation, c_active, c_feasible, c_low) == (
            u_py[0],
            u_py[1],
            violation,
            active,
            feasible,
            low,
        )
        kinds["met" if not active else "infeasible" if not feasible else "moved"] += 1
        if below == "hold" and active and feasible and u0 <= 0.0 < u[0]:
            kinds["not forward"] += 1
    assert min(kinds.values()) > 20, kinds  # every branch was reached


@needs_compiled
@pytest.mark.parametrize("which", MODELS)
def test_the_compiled_and_python_filters_agree_on_random_states_and_boxes(which, fitted):
    """Feasible steps agree to rounding; an infeasible step may pick another of the near-equal
    least-violating inputs (qp._least_violating keeps those within a thousandth), with the same
    violation to that thousandth."""
    model = model_of(which, fitted)
    f = SafetyFilter(model)
    xs, us = random_steps(model, 1000, seed=3)
    assert_twins_agree(f, python_twin(f), xs, us)


def test_a_model_off_any_lattice_filters_in_python():
    """Centres the learner did not place (here scattered by hand) are summed directly, which only
    the Python step does."""
    rng = np.random.default_rng(0)
    model = SafetyModel(
        sigma=0.4,
        centers=rng.uniform(0.0, 4.0, (40, 2)),
        theta=rng.normal(0.0, 1.0, 40),
        bias=0.5,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(UNICYCLE, 8),
    )
    f = SafetyFilter(model)
    assert not f.compiled
    assert f.filter(np.array([2.0, 2.0, 0.3]), np.array([0.5, 0.2])).u.shape == (2,)


@needs_compiled
def test_a_state_that_is_not_finite_is_refused_by_the_compiled_step():
    f = SafetyFilter(lattice_model())
    for bad in ([math.nan, 2.0, 0.0], [2.0, math.inf, 0.0], [2.0, 2.0, math.nan]):
        with pytest.raises(ValueError, match="finite"):
            f.filter(np.array(bad), np.array([0.5, 0.0]))


def test_a_state_far_off_the_lattice_sees_no_centre():
    """Far from every centre the window holds no node: h is the bias at every point, as in
    Python, and no cast of a huge coordinate goes wrong."""
    model = lattice_model()
    f = SafetyFilter(model)
    for x in ([1e9, -1e9, 0.2], [1e300, 3.0, -2.0], [-50.0, 2.0, 1.0]):
        result = f.filter(np.array(x), np.array([0.5, 0.1]))
        assert result.h == pytest.approx(model.bias)
        assert result.h == python_twin(f).filter(np.array(x), np.array([0.5, 0.1])).h


@needs_compiled
def test_a_filter_pickles_and_copies_with_its_compiled_step():
    """The compiled step's C memory does not pickle; a filter sent to another process, or copied,
    builds it again and filters the same."""
    f = SafetyFilter(lattice_model())
    x, u = np.array([2.1, 1.9, 0.4]), np.array([0.9, -0.3])
    for other in (pickle.loads(pickle.dumps(f)), copy.deepcopy(f)):
        assert other.compiled
        a, b = f.filter(x, u), other.filter(x, u)
        assert (a.u.tolist(), a.h, a.active, a.feasible) == (
            b.u.tolist(),
            b.h,
            b.active,
            b.feasible,
        )
    python = python_twin(f)
    assert not pickle.loads(pickle.dumps(python)).compiled


def test_a_compiled_step_that_refuses_the_model_leaves_the_filter_in_python(monkeypatch):
    """A stale build (another constructor) or arrays it cannot read: a warning, and the same
    filter in Python, never a filter that fails to build."""

    class Stale:
        def Step(self, *args):
            raise TypeError("function takes exactly 11 arguments (12 given)")

    monkeypatch.setattr(compiled, "_step", Stale())
    with pytest.warns(RuntimeWarning, match="filtering in Python"):
        f = SafetyFilter(lattice_model())
    assert not f.compiled
    assert f.filter(np.array([2.0, 2.0, 0.3]), np.array([0.5, 0.2])).u.shape == (2,)


@needs_compiled
def test_a_step_that_was_never_built_refuses_to_run():
    from casl.filter import _step

    bare = _step.Step.__new__(_step.Step)
    with pytest.raises(RuntimeError, match="not built"):
        bare.step(1.0, 2.0, 0.0, 0.0, -1.0, 1.0, 1.0, 0.5, 0.0)


@needs_compiled
def test_a_point_step_that_was_never_built_or_is_built_twice_refuses():
    from casl.filter import _step

    bare = _step.PointStep.__new__(_step.PointStep)
    with pytest.raises(RuntimeError, match="not built"):
        bare.step(1.0, 2.0, -1.0, -1.0, 1.0, 1.0, 0.5, 0.0, 0.0)
    f = SafetyFilter(point_model())
    with pytest.raises(RuntimeError, match="built once"):
        f._compiled.__init__([], 1, np.zeros(1), np.zeros(1), *[0.0] * 9)


def test_the_backend_is_chosen_by_name_and_a_missing_one_is_refused(monkeypatch):
    model = lattice_model()
    assert not SafetyFilter(model, backend="python").compiled
    assert SafetyFilter(model).compiled == ("compiled" in available_backends())
    with pytest.raises(BackendUnavailable, match="backend must be one of"):
        SafetyFilter(model, backend="fast")  # type: ignore[arg-type]
    monkeypatch.setattr(compiled, "_step", None)  # an installation built without it
    with pytest.raises(BackendUnavailable, match="not available"):
        SafetyFilter(model, backend="compiled")
    assert not SafetyFilter(model).compiled  # auto: Python


@needs_compiled
def test_asking_for_the_compiled_step_where_the_model_has_none_is_refused():
    off_lattice = SafetyModel(
        sigma=0.4, centers=[[0.0, 0.0], [0.37, 1.1]], theta=[1.0, -1.0], bias=0.5,
        dynamics="unicycle",
    )  # fmt: skip
    with pytest.raises(BackendUnavailable, match="lattice"):
        SafetyFilter(off_lattice, backend="compiled")


# The planar single integrator (the paper's system): its compiled step, _step.PointStep, against
# casl.filter.points._PointRows.step, and that step against the filter's generic numpy rows.


def point_model(seed=0, sigma=0.3, *, disc=False):
    """A single integrator's lattice model over a random walk, random weights: ``h`` at the
    position itself (``casl.model/v1``), or on six points of a disc of radius 0.15 round it
    (several rows a step: the polygon solver)."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.12, (300, 2)), axis=0) + 2.0
    centres = lattice_centers(walk, sigma)
    angle = 2.0 * np.pi * np.arange(6) / 6
    rims = 0.15 * np.column_stack([np.cos(angle), np.sin(angle)])
    points = (
        {"barrier": BarrierPoints("position", np.zeros((6, 2)), rims, np.ones(6, bool))}
        if disc
        else {}
    )
    theta = rng.normal(0.0, 1.5, len(centres))
    return SafetyModel(sigma=sigma, centers=centres, theta=theta, bias=0.3, **points)


POINT_MODELS = ["lattice", "disc", "paper"]


def point_model_of(which, paper_fit):
    return {
        "lattice": point_model,
        "disc": lambda: point_model(disc=True),
        "paper": lambda: paper_fit.model,
    }[which]()


def point_steps(model, n, seed):
    """Positions over the centres and a metre beyond, commands over the whole box."""
    rng = np.random.default_rng(seed)
    lo, hi = model.centers.min(axis=0) - 1.0, model.centers.max(axis=0) + 1.0
    f = SafetyFilter(model)
    return rng.uniform(lo, hi, (n, 2)), rng.uniform(f.u_min, f.u_max, (n, 2))


@pytest.mark.skipif(PUREPYTHON, reason="CASL_PUREPYTHON=1: pure Python on purpose")
def test_the_paper_systems_filter_runs_compiled(paper_fit):
    """The paper's single integrator on its fitted lattice model takes the compiled step; an
    installation that lost it would be ten times slower (bench/filter_latency.py --si)."""
    assert SafetyFilter(paper_fit.model).compiled
    assert SafetyFilter(point_model(disc=True)).compiled


@needs_compiled
@pytest.mark.parametrize("which", POINT_MODELS)
def test_the_compiled_point_rows_equal_the_python_rows_to_rounding(which, paper_fit):
    model = point_model_of(which, paper_fit)
    f = SafetyFilter(model)
    py = python_twin(f)
    xs, _ = point_steps(model, 400, seed=1)
    for x in xs:
        rows = np.array(f._compiled.rows(*x.tolist())).reshape(-1, 3)
        rows[:, 2] += model.bias
        np.testing.assert_allclose(rows, np.array(py._points.table(x)), rtol=1e-11, atol=1e-11)


@needs_compiled
@pytest.mark.parametrize("below", ["hold", "climb"])
@pytest.mark.parametrize("which", POINT_MODELS)
def test_the_compiled_point_qp_is_the_python_qp_on_the_same_rows(
    which, below, paper_fit, monkeypatch
):
    """Fed the compiled step's rows, the Python step returns the same input, violation, flags and
    least ``h`` bit for bit, under either rule below the level, in boxes narrowed at random."""
    model = point_model_of(which, paper_fit)
    f = SafetyFilter(model, config=FilterConfig(below_level=below))
    py = python_twin(f)
    rng = np.random.default_rng(5)
    xs, us = point_steps(model, 1500, seed=2)
    kinds = {"met": 0, "moved": 0, "infeasible": 0}
    for i, (x, u) in enumerate(zip(xs, us, strict=True)):
        lo, hi = f._box_lists if i % 2 else np.sort(rng.uniform(f.u_min, f.u_max, (2, 2)), 0)
        lo, hi = list(lo), list(hi)
        rows = np.array(f._compiled.rows(*x.tolist())).reshape(-1, 3).tolist()
        table = [[c0, c1, h + model.bias] for c0, c1, h in rows]
        monkeypatch.setattr(py._points, "table", lambda _x, t=table: t)
        u_py, violation, active, feasible, low = py._points.step(x, lo, hi, u.tolist())
        got = f._compiled.step(*x.tolist(), lo[0], lo[1], hi[0], hi[1], *u.tolist(), 0.0)
        assert got == (u_py[0], u_py[1], violation, active, feasible, low)
        kinds["met" if not active else "infeasible" if not feasible else "moved"] += 1
    assert min(kinds.values()) > 20, kinds  # every branch was reached


@pytest.mark.parametrize("below", ["hold", "climb"])
@pytest.mark.parametrize("which", POINT_MODELS)
def test_the_point_step_is_the_generic_step_on_the_numpy_rows(which, below, paper_fit):
    """The point step (casl.filter.points: rows as Python floats) is the filter's generic path (the rows of
    :meth:`SafetyFilter.build` from body points and rates, solved by ``casl.filter.solve``) to
    rounding: ``c_k = grad h`` exactly, as ``B_k = I`` and ``a_k = 0``."""
    model = point_model_of(which, paper_fit)
    py = SafetyFilter(model, config=FilterConfig(below_level=below), backend="python")
    xs, us = point_steps(model, 600, seed=4)
    moved = 0
    for x, u in zip(xs, us, strict=True):
        a = py.filter(x, u)
        b = solve(py.build(x, u))
        assert (a.active, a.feasible) == (b.active, b.feasible)
        assert a.h == pytest.approx(b.h, abs=1e-12)
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
        moved += a.active
    assert moved > 50


@needs_compiled
@pytest.mark.parametrize("dt", [None, 0.2])
@pytest.mark.parametrize("which", POINT_MODELS)
def test_the_compiled_and_python_point_filters_agree_on_random_states_and_boxes(
    which, dt, paper_fit
):
    """Without and with the sampled-data check (``FilterConfig.dt``, the same bisection)."""
    model = point_model_of(which, paper_fit)
    f = SafetyFilter(model, config=FilterConfig(dt=dt))
    xs, us = point_steps(model, 1000, seed=3)
    assert_twins_agree(f, python_twin(f), xs, us)


@pytest.mark.parametrize("backend", ["auto", "python"])
def test_a_point_state_that_is_not_finite_or_of_another_size_is_refused(backend):
    f = SafetyFilter(point_model(), backend=backend)
    for bad in ([math.nan, 2.0], [2.0, math.inf]):
        with pytest.raises(ValueError, match="finite"):
            f.filter(np.array(bad), np.array([0.5, 0.0]))
    with pytest.raises(ValueError, match="2 entries"):
        f.filter(np.array([2.0, 2.0, 0.0]), np.array([0.5, 0.0]))


def test_a_point_state_far_off_the_lattice_sees_no_centre():
    model = point_model()
    f = SafetyFilter(model)
    for x in ([1e9, -1e9], [1e300, 3.0], [-50.0, 2.0]):
        result = f.filter(np.array(x), np.array([0.5, 0.1]))
        assert result.h == pytest.approx(model.bias)
        assert result.h == python_twin(f).filter(np.array(x), np.array([0.5, 0.1])).h


@needs_compiled
def test_a_point_filter_pickles_with_its_compiled_step():
    f = SafetyFilter(point_model(disc=True))
    x, u = np.array([2.1, 1.9]), np.array([0.9, -0.3])
    other = pickle.loads(pickle.dumps(f))
    assert other.compiled
    a, b = f.filter(x, u), other.filter(x, u)
    assert (a.u.tolist(), a.h, a.active, a.feasible) == (b.u.tolist(), b.h, b.active, b.feasible)


def test_the_n_dimensional_single_integrator_filters_in_python():
    """Beyond the plane the local kernel's windows do not apply: the generic numpy path."""
    rng = np.random.default_rng(0)
    model = SafetyModel(
        sigma=0.6,
        centers=rng.uniform(0.0, 4.0, (40, 3)),
        theta=rng.normal(0.0, 1.0, 40),
        bias=0.5,
        dynamics_params={"u_min": [-1.0] * 3, "u_max": [1.0] * 3},
    )
    f = SafetyFilter(model)
    assert not f.compiled
    assert f.filter(np.full(3, 2.0), np.array([0.5, 0.2, -0.1])).u.shape == (3,)


def test_a_point_model_off_any_lattice_filters_in_python_as_the_generic_step():
    """Centres scattered by hand are summed directly (the local kernel's neighbourhoods), by the
    Python point step only, which still equals the generic rows solved."""
    rng = np.random.default_rng(1)
    model = SafetyModel(
        sigma=0.4,
        centers=rng.uniform(0.0, 4.0, (40, 2)),
        theta=rng.normal(0.0, 1.0, 40),
        bias=0.5,
    )
    f = SafetyFilter(model)
    assert not f.compiled
    for x, u in zip(rng.uniform(0.0, 4.0, (100, 2)), rng.uniform(-1.0, 1.0, (100, 2)), strict=True):
        a, b = f.filter(x, u), solve(f.build(x, u))
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
        assert a.h == pytest.approx(b.h, abs=1e-12)
