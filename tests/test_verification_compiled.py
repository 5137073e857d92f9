"""The verification's compiled cells (casl.assessment.verification._cells) against the numpy bounds
they stand in for: the same Taylor data, the same verdicts, the same statuses."""

import numpy as np
import pytest
from test_verification import CONFIG, half_model, half_world, random_model

import casl
from casl import verification as V
from casl.assessment.verification import backend, bounds, compiled
from casl.assessment.verification.assist import _candidates
from casl.core.backends import PUREPYTHON

SIDES = [(0.05, 2 * np.pi / 16), (0.0125, 2 * np.pi / 64)]
needs_compiled = pytest.mark.skipif(
    not compiled.AVAILABLE,
    reason="no compiled cells here (CASL_PUREPYTHON=1, or built without a C compiler)",
)


def assist_of(model: casl.SafetyModel, recovery: float | None) -> V._Assist:
    flt = casl.SafetyFilter(model)
    bp = model.points
    pts = V._Points(
        bp.anchors[:, 0].copy(), bp.rims.copy(), bp.learned.copy(), bp.rear_flags.copy()
    )
    u = _candidates(flt.u_min, flt.u_max)
    return V._Assist(
        flt.alpha, flt.level, flt.u_min, flt.u_max, pts, u, V._tail(model), recovery=recovery
    )


def cells_of(rng, side, dth, recovery=None, n=400, model=None):
    """Random cells over a model's floor: ``random_model``'s (mixed signs, no structure) or, given,
    ``model``'s, in ``x < 0`` (where ``half_model`` is safe, so the rows hold in places)."""
    x_max = 0.8 if model is None else 0.0
    model = random_model(rng) if model is None else model
    a = assist_of(model, recovery)
    floor = V._Floor(model, np.array([-2.0, -2.0]), np.array([2.0, 2.0]), 0.0125)
    pack = V._Pack(floor, (floor.f + side) / np.sqrt(2) + a.pts.ahead.max() * dth / 2)
    lo = np.column_stack(
        [
            rng.uniform(-0.8 - (x_max == 0.0) * 0.2, x_max, n),
            rng.uniform(-0.8, 0.8, n),
            rng.uniform(-np.pi, np.pi - dth, n),
        ]
    )
    return a, pack, lo


@pytest.mark.skipif(PUREPYTHON, reason="CASL_PUREPYTHON=1: pure Python on purpose")
def test_the_installed_package_has_the_compiled_cells():
    """`pip install` builds casl/verification/_cells.pyx and _cells_core.c; without them `casl
    verify` falls back to numpy and takes two to four times as long, so an installation that lost
    them must not pass unnoticed."""
    assert compiled.AVAILABLE


@needs_compiled
@pytest.mark.parametrize("side, dth", SIDES)
def test_the_compiled_taylor_data_range_of_h_and_screen_equal_numpys(side, dth, rng):
    a, pack, lo = cells_of(rng, side, dth)
    want = bounds._expand(pack, a, lo, side, dth)
    want_lo, want_hi = bounds._h_range(want, a)
    got, got_lo, got_hi, _, terms = compiled.expand(pack, a, lo, side, dth)
    for name in compiled.FIELDS:
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-13, atol=0)
    np.testing.assert_array_equal(got.theta, want.theta)
    np.testing.assert_allclose(got.rho, want.rho, rtol=1e-15)
    assert (got.r_xy, got.r_th, got.half) == (want.r_xy, want.r_th, want.half)
    np.testing.assert_allclose(got_lo, want_lo, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(got_hi, want_hi, rtol=1e-13, atol=1e-15)
    # the screen from the compiled terms: the same guesses, bit for bit, for every cell or some
    np.testing.assert_array_equal(terms, bounds._screen_terms(want, a))
    by_input, by_cell = bounds._penalties(a, lo, dth)
    np.testing.assert_array_equal(
        bounds._screen(got, a, by_input, by_cell, terms=terms),
        bounds._screen(want, a, by_input, by_cell),
    )
    rows = np.arange(0, len(lo), 3)
    np.testing.assert_array_equal(
        bounds._screen(got, a, by_input, by_cell[rows], rows, terms),
        bounds._screen(want, a, by_input, by_cell[rows], rows),
    )


@needs_compiled
def test_the_compiled_cells_read_the_floor_packs_rows_by_floors_names(rng, monkeypatch):
    """The pack's order of fields is written once, in casl.assessment.verification.floor (``_H`` ...
    ``_T``): with its rows put in another order and those names moved with them, the compiled Taylor
    data stay the same, bit for bit; and the fields of expand's output are _Cells' by name."""
    from casl.assessment.verification import floor as fl

    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, model=half_model(0.25))
    names = ["_H", "_GX", "_GY", "_HXX", "_HXY", "_HYY", "_THIRD", "_M", "_T"]
    want = compiled.expand(pack, a, lo, side, dth)[3]
    order = rng.permutation(len(names))  # field i goes to row order[i]
    moved = np.empty_like(pack.fields)
    for i, name in enumerate(names):
        moved[order[i]] = pack.fields[getattr(fl, name)]
        monkeypatch.setattr(fl, name, int(order[i]))
    pack.fields = moved
    np.testing.assert_array_equal(compiled.expand(pack, a, lo, side, dth)[3], want)
    assert set(compiled.FIELDS) | {"theta", "rho", "r_xy", "r_th", "half"} == set(
        bounds._Cells.__dataclass_fields__
    )


@needs_compiled
@pytest.mark.parametrize("side, dth", SIDES)
@pytest.mark.parametrize("structured", [False, True])
def test_the_compiled_screen_picks_numpys_candidates_ties_included(side, dth, structured, rng):
    """The m best candidates by the screen, ties to the lower index, as numpy's stable sort picks
    them: the same for every cell, where ties at the cut do occur (the candidates' grid is
    symmetric) and with NaN guesses (last), for one to eight candidates."""
    model = half_model(0.25) if structured else None
    a, pack, lo = cells_of(rng, side, dth, model=model, n=1500)
    cells, _, _, _, terms = compiled.expand(pack, a, lo, side, dth)
    terms[rng.choice(len(lo), 20), 0, 0] = np.nan  # a NaN guess for the inputs moving the chair
    by_input, by_cell = bounds._penalties(a, lo, dth)
    rows = np.sort(rng.choice(len(lo), 900, replace=False))
    guess = bounds._screen(cells, a, by_input, by_cell[rows], rows, terms)
    assert np.isnan(guess).any()
    ranked = -np.sort(-guess, axis=1)
    assert np.any(ranked[:, 2] == ranked[:, 3])  # a tie at the cut: the rule is exercised
    for m in (1, 3, 8):
        np.testing.assert_array_equal(
            compiled.screen(terms, rows, a, by_input, by_cell[rows], m), bounds._best(guess, m)
        )


def test_the_best_candidates_break_ties_by_the_lower_index_and_put_nan_last():
    guess = np.array([[1.0, 3.0, 3.0, np.nan, 2.0, 3.0]], np.float32)
    np.testing.assert_array_equal(bounds._best(guess, 4), [[1, 2, 5, 4]])


@needs_compiled
def test_the_compiled_screen_refuses_rows_past_the_cells_and_too_many_candidates(rng):
    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, n=10)
    _, _, _, _, terms = compiled.expand(pack, a, lo, side, dth)
    by_input, by_cell = bounds._penalties(a, lo, dth)
    with pytest.raises(IndexError):
        compiled.screen(terms, np.array([10]), a, by_input, by_cell[:1], 3)
    with pytest.raises(ValueError, match="candidates"):
        compiled.screen(terms, np.arange(10), a, by_input, by_cell, 9)


@needs_compiled
def test_the_compiled_narrowing_by_the_squares_bounds_equals_numpys(rng):
    """h's range at the points narrowed by a parent's bounds (upper at learned points, lower
    elsewhere), the parent's rows replaced, and each cell outside, stopped or in the band as
    numpy's arrays say: all three verdicts occur."""
    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, model=half_model(0.25), n=600)
    _, hlo, hhi, data, _ = compiled.expand(pack, a, lo, side, dth)
    rest = np.sort(rng.choice(900, len(lo), replace=False))  # cell i is row rest[i] of tight
    tight = np.where(a.pts.learned, np.inf, -np.inf) * np.ones((900, 1))
    tight[rest] = np.where(a.pts.learned, hhi, hlo) + rng.normal(0.0, 0.3, hlo.shape)
    learned = a.pts.learned
    want_hi = np.where(learned, np.minimum(hhi, tight[rest]), hhi)
    want_lo = np.where(learned, hlo, np.maximum(hlo, tight[rest]))
    want_tight = tight.copy()
    want_tight[rest] = np.where(learned, want_hi, want_lo)
    outside = (want_hi[:, learned] < a.level).any(axis=1)
    stop = ~outside & (want_lo[:, ~learned] >= a.level).all(axis=1)
    got_outside, got_stop = compiled.tighten(data, tight, rest, a)
    np.testing.assert_array_equal(hhi, want_hi)  # in place, on expand's arrays
    np.testing.assert_array_equal(hlo, want_lo)
    np.testing.assert_array_equal(tight, want_tight)
    np.testing.assert_array_equal(got_outside, outside)
    np.testing.assert_array_equal(got_stop, stop)
    assert outside.any() and stop.any() and (~outside & ~stop).any()


@needs_compiled
@pytest.mark.parametrize("side, dth", SIDES)
@pytest.mark.parametrize("recovery", [None, 0.5, 3.0], ids=["linear", "gentler", "steeper"])
@pytest.mark.parametrize("which", ["random", "half"])
def test_the_compiled_verdicts_equal_numpys_reduction_of_the_row_bounds(
    side, dth, recovery, which, rng
):
    """For a band of cells, each with the screen's two best inputs and a random one (some rows
    exempt, by candidate and by cell): certified by the bounds, and met at the centre, exactly
    where numpy's arrays say so; on ``half_model``, both verdicts both ways (not vacuous)."""
    model = half_model(0.25) if which == "half" else None
    a, pack, lo = cells_of(rng, side, dth, recovery, model=model)
    c, hlo, _, data, _ = compiled.expand(pack, a, lo, side, dth)
    rows = np.flatnonzero(rng.random(len(lo)) < 0.7)  # a band: some cells of the expansion
    sub = bounds._take(c, rows)
    by_input, by_cell = bounds._penalties(a, lo[rows], dth)
    guess = bounds._screen(sub, a, by_input, by_cell)
    tries = np.column_stack(
        [
            np.argpartition(-guess, 1, axis=1)[:, :2],
            rng.integers(0, len(a.candidates), len(rows)),
        ]
    )
    got_ok, got_near = compiled.bounded(
        data, rows, a, tries, hlo[rows], by_input, by_cell, side, dth
    )
    bound, value = bounds._row_bounds(sub, a, a.candidates[tries], hlo[rows])
    free = (by_input.T[tries] + by_cell[:, None, :]).astype(float)
    ok = ((bound + free).min(axis=2) >= 0).any(axis=1)
    near = ((value + free).min(axis=2) >= 0).any(axis=1)
    np.testing.assert_array_equal(got_ok, ok)
    np.testing.assert_array_equal(got_near, near)
    if which == "half":
        assert 0 < ok.sum() < len(rows) and 0 < near.sum() < len(rows)


@needs_compiled
@pytest.mark.parametrize("side, dth", SIDES)
@pytest.mark.parametrize("recovery", [None, 0.5, 3.0], ids=["linear", "gentler", "steeper"])
@pytest.mark.parametrize("most", [8, 3])
def test_the_compiled_violation_search_equals_numpys(side, dth, recovery, most, rng, monkeypatch):
    """On ``half_model(0.07)``'s floor, where the rim ahead meets a cliff no input climbs fast
    enough: the cells proved violated are numpy's, some and not all of them with the full search
    (not vacuous); with the search cut to three rows as well."""
    from casl.assessment.verification import classify

    monkeypatch.setattr(classify, "VIOLATION_ROWS", most)
    a, pack, lo = cells_of(rng, side, dth, recovery, n=600, model=half_model(0.07))
    lo[:, 0] = rng.uniform(-0.8, -0.2, len(lo))  # about S's edge, x = -0.42
    c, _, _, data, _ = compiled.expand(pack, a, lo, side, dth)
    rows = np.flatnonzero(rng.random(len(lo)) < 0.8)
    got = compiled.violated(data, rows, c, a, most)
    want = classify._violated(bounds._take(c, rows), a)
    np.testing.assert_array_equal(got, want)
    assert want.sum() < len(rows)
    if most == 8:  # with three rows and the gentler recovery, none is proved on this floor
        assert want.any()


@needs_compiled
def test_the_compiled_exact_feasibility_test_equals_numpys(rng):
    """Random rows through random points of the box, some unused: feasible exactly where
    ``rows.feasible_rows`` says, including thin polygons that no candidate input lies in."""
    from casl.assessment.verification.rows import feasible_rows

    u_min, u_max = np.array([-0.5, -1.5]), np.array([1.2, 1.5])
    n, k = 4000, 6
    angle = rng.uniform(0, 2 * np.pi, (n, k))
    c = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    through = u_min + rng.random((n, k, 2)) * (u_max - u_min)
    d = np.einsum("nkj,nkj->nk", c, through) + rng.normal(0.0, 0.05, (n, k))
    used = rng.random((n, k)) < 0.8
    want = feasible_rows(c, d, used, u_min, u_max)
    np.testing.assert_array_equal(compiled.feasible_rows(c, d, used, u_min, u_max), want)
    candidates = _candidates(u_min, u_max)
    met = np.all(((c @ candidates.T) - d[..., None] >= 0) | ~used[..., None], axis=1).any(axis=1)
    assert 0 < want.sum() < n and np.any(want & ~met)  # feasible where no candidate shows it


@needs_compiled
def test_the_violation_search_refuses_more_rows_than_it_holds(rng):
    a, pack, lo = cells_of(rng, *SIDES[0], n=4)
    c, _, _, data, _ = compiled.expand(pack, a, lo, *SIDES[0])
    with pytest.raises(ValueError, match="most"):
        compiled.violated(data, np.arange(4), c, a, 9)


@needs_compiled
@pytest.mark.parametrize("side, dth", SIDES)
@pytest.mark.parametrize("recovery", [None, 0.5, 3.0], ids=["linear", "gentler", "steeper"])
@pytest.mark.parametrize("screen", [True, False], ids=["screened", "given"])
def test_the_compiled_cells_classified_start_to_end_equal_numpys_steps(
    side, dth, recovery, screen, rng
):
    """``compiled.classify`` (each cell from its Taylor data to its violation search in one pass)
    against numpy's steps (``classify._band``) on cells about ``half_model(0.07)``'s cliff, some
    rows of ``tight`` narrowing them: the same statuses, all four of them, the same candidates
    (screened, or the given ones kept) and the same narrowed bounds."""
    from casl.assessment.verification import classify

    a, pack, lo = cells_of(rng, side, dth, recovery, n=800, model=half_model(0.07))
    lo[:, 0] = rng.uniform(-0.9, -0.1, len(lo))  # about S's edge, x = -0.42
    rest = np.sort(rng.choice(1000, len(lo), replace=False))  # cell i is row rest[i] of tight
    tight = np.where(a.pts.learned, np.inf, -np.inf) * np.ones((1000, 1))
    _, hlo, hhi, _, _ = compiled.expand(pack, a, lo, side, dth)
    narrowed = rng.random(len(lo)) < 0.3
    tight[rest[narrowed]] = (np.where(a.pts.learned, hhi, hlo) + rng.normal(0.0, 0.05, hlo.shape))[
        narrowed
    ]
    given = rng.integers(0, len(a.candidates), (len(lo), classify.TRIES))
    # numpy's steps on the cells rest of a level of 1000 (the others settled by the squares)
    status = np.full(1000, V.UNKNOWN, np.int8)
    best = np.zeros((1000, classify.TRIES), np.int64)
    best[rest] = 0 if screen else given
    want_tight = tight.copy()
    full = np.zeros((1000, 3))
    full[rest] = lo
    classify._band(pack, a, full, side, dth, rest, status, screen, best, want_tight)
    by_input, by_cell = bounds._penalties(a, lo, dth)
    got, got_best = compiled.classify(
        pack,
        a,
        lo,
        side,
        dth,
        tight,
        rest,
        by_input,
        by_cell,
        None if screen else given,
        classify.TRIES,
        classify.VIOLATION_ROWS,
    )
    np.testing.assert_array_equal(got, status[rest])
    np.testing.assert_array_equal(got_best, best[rest])
    np.testing.assert_array_equal(tight, want_tight)
    assert set(np.unique(got)) == {V.CERTIFIED, V.VIOLATED, V.UNKNOWN, V.OUTSIDE}


@needs_compiled
def test_the_compiled_classification_refuses_bad_rows_and_a_point_off_the_floor(rng):
    from casl.assessment.verification import classify

    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, n=6)
    tight = np.zeros((6, len(a.pts.ahead)))
    by_input, by_cell = bounds._penalties(a, lo, dth)

    def run(lo, rest, best=None, tries=classify.TRIES):
        return compiled.classify(
            pack, a, lo, side, dth, tight, rest, by_input, by_cell, best, tries, 8
        )

    with pytest.raises(IndexError, match="out of range"):
        run(lo, np.arange(6) + 1)
    with pytest.raises(IndexError, match="out of range"):
        run(lo, np.arange(6), np.full((6, 3), len(a.candidates)))
    with pytest.raises(ValueError, match="tries"):
        run(lo, np.arange(6), tries=9)
    with pytest.raises(ValueError, match="by_cell"):
        compiled.classify(
            pack, a, lo, side, dth, tight, np.arange(6), by_input, by_cell[:3], None, 3, 8
        )
    lo[3, :2] = (9.0, 0.0)  # the floor spans -2 .. 2 m
    with pytest.raises(IndexError, match="off the floor"):
        run(lo, np.arange(6))


@needs_compiled
def test_the_compiled_windows_equal_the_running_extremes_read_at_their_starts(rng):
    """Over random windows of the floor's squares, 1 to 14 a side, some running past its last
    row or column: the largest ``hhi`` (learned points) or least ``hlo`` (the others) of each,
    as ``floor._running``'s extremes of the whole floor read at the window's start."""
    from casl.assessment.verification import floor as fl

    side, dth = SIDES[0]
    _, pack, _ = cells_of(rng, side, dth, model=half_model(0.25))
    floor = pack.floor
    rows, cols = floor.shape
    k, n = 12, 500
    wa, wb = rng.integers(1, 15, k), rng.integers(1, 15, k)
    learned = np.arange(k) % 2 == 0
    a0 = rng.integers(0, rows, (n, k))
    b0 = rng.integers(0, cols, (n, k))
    a0[:50], b0[50:100] = rows - 3, cols - 1  # windows past the floor's edge
    want = np.empty((n, k))
    for j in range(k):
        arr, op = (floor.hhi, max) if learned[j] else (floor.hlo, min)
        want[:, j] = fl._running(arr, (int(wa[j]), int(wb[j])), op)[a0[:, j], b0[:, j]]
    np.testing.assert_array_equal(compiled.windows(floor, a0, b0, wa, wb, learned), want)


@needs_compiled
def test_the_squares_range_is_the_same_with_and_without_the_compiled_windows(rng):
    """Every point's box of the cells of one heading sector: its first square and span (``starts``)
    and the extremes over it (``windows``) give numpy's bounds; no cell, no bound (the false-safe
    search may find no cell by an obstacle at some level)."""
    from casl.assessment.verification import floor as fl

    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, model=half_model(0.25))
    lo[:, 2] = -np.pi + 3 * dth  # one heading sector
    pack.floor.compiled = True
    fast = backend.square_range(pack.floor, a.pts, lo, side, dth)
    none = backend.square_range(pack.floor, a.pts, lo[:0], side, dth)
    np.testing.assert_array_equal(fast, fl._square_range(pack.floor, a.pts, lo, side, dth))
    assert none.shape == fl._square_range(pack.floor, a.pts, lo[:0], side, dth).shape
    assert none.shape == (0, len(a.pts.ahead))


@needs_compiled
def test_the_compiled_windows_refuse_a_start_off_the_floor(rng):
    side, dth = SIDES[0]
    _, pack, _ = cells_of(rng, side, dth, n=4)
    rows, _ = pack.floor.shape
    start = np.zeros((3, 2), np.int64)
    ones = np.ones(2, np.int64)
    learned = np.array([True, False])
    with pytest.raises(IndexError, match="off the floor"):
        compiled.windows(pack.floor, start + rows, start, ones, ones, learned)
    with pytest.raises(IndexError, match="off the floor"):
        compiled.windows(pack.floor, start, start - 1, ones, ones, learned)
    with pytest.raises(ValueError, match="one square"):
        compiled.windows(pack.floor, start, start, ones * 0, ones, learned)


@needs_compiled
@pytest.mark.parametrize(
    "width, cfg",
    [(0.07, CONFIG), (0.25, V.VerifyConfig(cell=0.1, headings=8, min_cell=0.025))],
    ids=["violated", "refined"],
)
def test_every_cell_has_the_same_status_with_and_without_the_compiled_cells(width, cfg):
    model, world = half_model(width), half_world()
    fast = V.verify(model, world, cfg.model_copy(update={"backend": "compiled"}))
    slow = V.verify(model, world, cfg.model_copy(update={"backend": "python"}))
    np.testing.assert_array_equal(fast.lo, slow.lo)
    np.testing.assert_array_equal(fast.status, slow.status)
    np.testing.assert_array_equal(fast.witness, slow.witness)
    assert len(np.unique(fast.status)) >= 3  # certified, outside and violated or unknown


@needs_compiled
def test_a_barrier_point_off_the_floors_grid_is_an_index_error(rng):
    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, n=5)
    lo[3, :2] = (9.0, 0.0)  # the floor spans -2 .. 2 m
    with pytest.raises(IndexError, match="off the floor"):
        compiled.expand(pack, a, lo, side, dth)


@needs_compiled
def test_mismatched_arrays_are_refused_not_read_past_their_end(rng):
    side, dth = SIDES[0]
    a, pack, lo = cells_of(rng, side, dth, n=8)
    _, hlo, _, data, _ = compiled.expand(pack, a, lo, side, dth)
    rows = np.arange(8)
    tries = np.zeros((8, 3), np.int64)
    by_input, by_cell = bounds._penalties(a, lo, dth)
    with pytest.raises(ValueError, match="hlo"):
        compiled.bounded(data, rows, a, tries, hlo[:4], by_input, by_cell, side, dth)
    with pytest.raises(IndexError, match="out of range"):
        compiled.bounded(data, rows + 8, a, tries, hlo, by_input, by_cell, side, dth)
    with pytest.raises(IndexError, match="out of range"):
        compiled.bounded(data, rows, a, tries + 99, hlo, by_input, by_cell, side, dth)


def test_the_backend_is_chosen_by_name_and_a_missing_one_is_refused(monkeypatch):
    assert V.available_backends() == (("compiled", "python") if compiled.AVAILABLE else ("python",))
    assert not backend.chosen("python")
    assert backend.chosen("auto") == compiled.AVAILABLE
    monkeypatch.setattr(compiled, "AVAILABLE", False)  # an installation built without them
    with pytest.raises(casl.core.errors.BackendUnavailable, match="not available"):
        V.verify(half_model(0.25), half_world(), CONFIG.model_copy(update={"backend": "compiled"}))
    with pytest.raises(ValueError, match="backend"):
        V.VerifyConfig(backend="fast")  # type: ignore[arg-type]
