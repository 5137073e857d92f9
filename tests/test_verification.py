"""casl.verify: certified cells are sound, false-safe floor is never missed, a known violation is
found, the training data's margins, and bad input refused."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import casl
from casl.assessment.verification import (
    CERTIFIED,
    OUTSIDE,
    VIOLATED,
    Verification,
    VerifyConfig,
    verify,
)
from casl.core.barrier import BarrierPoints
from casl.core.errors import InvalidConfig

CONFIG = VerifyConfig(cell=0.05, headings=8, min_cell=0.05)

# verify certifies the rows of the former rule below the level, ``recovery (level - h)`` (the
# default, "hold", asks only that h not fall there, which standing still always meets)
CLIMB = casl.FilterConfig(below_level="climb")


def half_world() -> casl.World:
    """A 3 m floor with one round obstacle where ``h`` says safe (false-safe floor)."""
    return casl.World.model_validate(
        {
            "name": "half",
            "bounds": [-1.2, 1.2, -1.2, 1.2],
            "obstacles": [{"kind": "circle", "center": [-0.9, 0.6], "radius": 0.15}],
            "starts": [{"x": 0.9, "y": -0.9}],
            "goal": {"center": [0.9, 0.9], "radius": 0.2},
        }
    )


def half_model(width: float = 0.07) -> casl.SafetyModel:
    """``h`` about 1 for ``x < 0`` (a lattice of narrow centres), falling within a few widths to
    a flat -1 beyond: a chair near the edge heading +x has its look-ahead rim on the flat part,
    where no input raises ``h`` at the rate even the filter's gentler ``recovery`` asks: a known
    violation. ``S`` is about ``x < -0.42`` at the default width."""
    g = np.arange(-1.8, 1e-9, width)
    centres = np.stack(np.meshgrid(g, np.arange(-1.8, 1.8 + 1e-9, width)), -1).reshape(-1, 2)
    unit = casl.SafetyModel(
        sigma=width, centers=centres, theta=np.ones(len(centres)), bias=0.0, dynamics="unicycle"
    )
    scale = 2.0 / float(unit.h([[-0.9, 0.0]])[0])
    return casl.SafetyModel(
        sigma=width,
        centers=centres,
        theta=scale * np.ones(len(centres)),
        bias=-1.0,
        dynamics="unicycle",
        barrier=BarrierPoints.footprint(casl.Unicycle()),
    )


@pytest.fixture(scope="module")
def half() -> tuple[casl.SafetyModel, casl.World, Verification]:
    model, world = half_model(), half_world()
    return model, world, verify(model, world, CONFIG)


@pytest.fixture(scope="module")
def smooth() -> tuple[casl.SafetyModel, casl.World, Verification]:
    model, world = half_model(0.25), half_world()
    return model, world, verify(model, world, CONFIG)


@pytest.fixture(scope="module")
def refined() -> tuple[casl.SafetyModel, casl.World, Verification]:
    """The smooth model bisected twice: cells whose look-ahead rim is below the level, where
    only the rows' bounds (steering, braking, reversing) can certify."""
    model, world = half_model(0.25), half_world()
    return model, world, verify(model, world, VerifyConfig(cell=0.1, headings=8, min_cell=0.025))


def _leaf_of(v: Verification, states: np.ndarray) -> np.ndarray:
    """Index of the leaf cell holding each state: the cells tile the state space, each on the
    grid of its own size, so look the state up on each size's grid."""
    wrapped = states.copy()
    wrapped[:, 2] = (wrapped[:, 2] + np.pi) % (2 * np.pi) - np.pi
    size = np.round(v.hi - v.lo, 9)
    found = np.full(len(states), -1)
    origin = np.array([v.lo[:, 0].min(), v.lo[:, 1].min(), -np.pi])
    for step in np.unique(size, axis=0):
        mine = np.flatnonzero(np.all(size == step, axis=1))

        def key_of(x: np.ndarray, step: np.ndarray = step) -> tuple[np.ndarray, ...]:
            return tuple(np.floor((x - origin) / step + 1e-9).astype(np.int64).T)

        table = {
            k: i
            for k, i in zip(zip(*key_of(v.lo[mine] + step / 2), strict=True), mine, strict=True)
        }
        for n, k in enumerate(zip(*key_of(wrapped), strict=True)):
            if k in table:
                assert found[n] == -1, "cells overlap"
                found[n] = table[k]
    assert np.all(found >= 0), "every state lies in a cell"
    return found


def _in_s(model: casl.SafetyModel, states: np.ndarray, level: float) -> np.ndarray:
    return model.h_states(states) >= level


def _sample_in(v: Verification, which: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` states uniformly in the cells ``which`` (by volume)."""
    vol = v.volume[which]
    pick = rng.choice(which, size=n, p=vol / vol.sum())
    return v.lo[pick] + rng.random((n, 3)) * (v.hi[pick] - v.lo[pick])


@pytest.mark.parametrize("which", ["half", "smooth", "refined"])
def test_states_in_certified_cells_admit_a_bounded_input(which, request, rng):
    model, _, v = request.getfixturevalue(which)
    certified = np.flatnonzero(v.status == CERTIFIED)
    assert len(certified) > 100
    states = _sample_in(v, certified, 2500, rng)
    states = states[_in_s(model, states, v.level)]
    assert len(states) > 1000
    f = casl.SafetyFilter(model)
    assert all(f.feasible(x) for x in states)


def test_states_certified_by_the_rows_bounds_admit_a_bounded_input(refined, rng):
    """States of certified cells where stopping is not enough (the look-ahead rim below the
    level): what only the bounds of the rows over the cell can prove."""
    model, _, v = refined
    states = _sample_in(v, np.flatnonzero(v.status == CERTIFIED), 20000, rng)
    ahead = (
        states[:, None, :2]
        + model.points.rims[None]
        + model.points.anchors[None, :, :1]
        * (np.stack([np.cos(states[:, 2]), np.sin(states[:, 2])], -1)[:, None])
    )
    h = model.h(ahead.reshape(-1, 2)).reshape(len(states), -1)
    steer = _in_s(model, states, v.level) & (h[:, ~model.points.learned].min(axis=1) < v.level)
    assert steer.sum() > 1000
    f = casl.SafetyFilter(model)
    assert all(f.feasible(x) for x in states[steer][:3000])


def test_every_false_safe_state_lies_in_a_flagged_cell(half, rng):
    model, world, v = half
    xmin, xmax, ymin, ymax = world.bounds
    n = 8000
    states = np.column_stack(
        [
            rng.uniform(xmin, xmax, n),
            rng.uniform(ymin, ymax, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    touching = world.obstacle_distance(states[:, :2], casl.Unicycle().radius) < 0
    false_safe = touching & _in_s(model, states, v.level)
    assert false_safe.sum() > 50  # the test can fail: such states exist
    assert np.all(v.false_safe[_leaf_of(v, states[false_safe])])
    assert v.false_safe_area > 0
    # And cells with no way of being in {h >= level} are never flagged.
    assert not np.any(v.false_safe & (v.status == OUTSIDE))


def test_a_known_violation_is_reported_violated_there(half):
    """Heading +x just inside the edge, the look-ahead rim is on the flat part of h (-1): no input
    raises it, whatever the speed or turn. (At -0.5 the state is infeasible too, but the climb
    the default recovery asks there, 0.25 (level - h), is within the centre's error bounds.)"""
    model, _, v = half
    x = np.array([-0.44, 0.03, 0.1])
    assert _in_s(model, x[None], v.level)[0]
    climbing = casl.SafetyFilter(model, config=CLIMB)
    assert not climbing.feasible(x)
    cell = _leaf_of(v, x[None])[0]
    assert v.status[cell] == VIOLATED
    witness = v.witness[cell]
    assert np.all(v.lo[cell] <= witness) and np.all(witness <= v.hi[cell])
    assert not climbing.feasible(witness)


def test_violated_cells_witnesses_are_infeasible_states_of_the_set(half):
    model, _, v = half
    bad = np.flatnonzero(v.status == VIOLATED)
    assert len(bad) > 0
    f = casl.SafetyFilter(model, config=CLIMB)
    w = v.witness[bad]
    assert np.all(_in_s(model, w, v.level))
    assert not any(f.feasible(x) for x in w[:200])


def test_the_cells_tile_the_floor_and_the_headings(half):
    _, world, v = half
    xmin, xmax, ymin, ymax = world.bounds
    assert np.isclose(v.volume.sum(), (xmax - xmin) * (ymax - ymin) * 2 * np.pi)


def test_the_cells_tile_the_state_space_and_the_shares_leave_the_outside_out(refined):
    """The leaves cover the world's floor times every heading, each point once (their volumes add
    up to it), and a share is of the floor not ``outside``: obstacles' cells count in neither."""
    _, world, v = refined
    x0, x1, y0, y1 = world.bounds
    np.testing.assert_allclose(v.volume.sum(), (x1 - x0) * (y1 - y0) * 2 * np.pi, rtol=1e-9)
    assert np.all(v.hi > v.lo)
    inside = v.volume[v.status != OUTSIDE].sum()
    certified = v.volume[v.status == CERTIFIED].sum()
    assert 0 < inside < v.volume.sum()  # the obstacle's cells are outside
    assert v.share("certified") == pytest.approx(certified / inside)
    assert v.share("certified") > certified / v.volume.sum()


def test_the_cells_are_the_same_on_one_thread_or_several(refined, monkeypatch):
    """Threads share out the chunks of cells of each level; each chunk's cells come out as on
    one thread, whichever thread ends first."""
    import casl.assessment.verification.bisection as bisection

    monkeypatch.setattr(bisection, "CHUNK", 256)  # many chunks, so the threads interleave
    model, world, _ = refined
    cfg = VerifyConfig(cell=0.1, headings=8, min_cell=0.025)
    one, three = (verify(model, world, cfg.model_copy(update={"threads": n})) for n in (1, 3))
    assert len(one.status) > 4 * 256
    for name in ("lo", "hi", "status", "false_safe", "witness"):
        np.testing.assert_array_equal(getattr(one, name), getattr(three, name))
    assert one.margins is not None and three.margins is not None
    assert one.margins.summary() == three.margins.summary()


def test_json_document_has_cells_and_summary(half):
    _, _, v = half
    doc = json.loads(json.dumps(v.to_json_dict()))
    assert doc["format"] == "casl.verification/v1"
    assert 0 < len(doc["cells"]) < len(v.lo)  # siblings that agree are merged
    cell = doc["cells"][0]
    assert set(cell) >= {"lo", "hi", "status", "false_safe"}
    assert doc["summary"]["certified_share"] == pytest.approx(v.share())
    assert doc["summary"]["false_safe_area_m2"] == pytest.approx(v.false_safe_area)
    violated = [c for c in doc["cells"] if c["status"] == "violated"]
    assert violated and all(len(c["witness"]) == 3 for c in violated)


def test_merged_cells_say_what_their_leaves_say(half, rng):
    _, world, v = half
    lo, hi, status, false_safe, _ = v.merged()
    vol = np.prod(hi - lo, axis=1)
    for code in range(4):
        assert np.isclose(vol[status == code].sum(), v.volume[v.status == code].sum())
    xmin, xmax, ymin, ymax = world.bounds
    states = np.column_stack(
        [
            rng.uniform(xmin, xmax, 300),
            rng.uniform(ymin, ymax, 300),
            rng.uniform(-np.pi, np.pi, 300),
        ]
    )
    leaf = _leaf_of(v, states)
    inside = np.all((lo[None] <= states[:, None]) & (states[:, None] < hi[None]), axis=2)
    assert np.all(inside.sum(axis=1) == 1)
    cell = inside.argmax(axis=1)
    assert np.array_equal(status[cell], v.status[leaf])
    assert np.array_equal(false_safe[cell], v.false_safe[leaf])


# ---- margins ---------------------------------------------------------------------------------


def test_margins_report_every_sample_and_the_worst_of_each_kind(paper_data, paper_fit):
    # The paper scenario is a single integrator: its margins still read off the model.
    m = casl.margins(paper_fit.model, paper_data)
    assert set(m.values) == {"safe", "semisafe", "condition", "contact"}
    for kind, values in m.values.items():
        worst = m.worst[kind]
        if len(values):
            assert worst is not None and worst.margin == pytest.approx(values.min())
    assert np.all(m.values["contact"] > 0) == bool(paper_fit.credit.contacts_blamed.all())
    ids = {d.id for d in paper_data.demonstrations if d.label == "safe"}
    assert m.worst["safe"] is not None and m.worst["safe"].run in ids


def test_margins_evaluate_h_by_the_lattice_as_the_model_does(rng, monkeypatch):
    """Where each width's centres lie on a grid (two widths of lattices here), the margins' h
    by the grid's factors equals ``model.h`` to rounding; scattered centres take ``model.h``."""
    from casl.assessment.verification.margins import _h
    from casl.core.kernel import lattice_centers

    walk = np.cumsum(rng.normal(0.0, 0.12, (300, 2)), axis=0)
    wide, narrow = lattice_centers(walk, 0.3), lattice_centers(walk[:80], 0.1)
    centres = np.concatenate([wide, narrow])
    lattice = casl.SafetyModel(
        sigma=0.3,
        centers=centres,
        theta=rng.normal(0.0, 2.0, len(centres)),
        bias=0.3,
        dynamics="unicycle",
        widths=np.r_[np.full(len(wide), 0.3), np.full(len(narrow), 0.1)],
    )
    points = walk + rng.normal(0.0, 0.5, walk.shape)
    want = lattice.h(points)
    with monkeypatch.context() as patch:  # the lattice's own sums, not the dense one
        patch.setattr(casl.SafetyModel, "h", lambda *_: pytest.fail("the dense h was used"))
        got = _h(lattice, points)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
    scattered = random_model(rng)
    assert np.array_equal(_h(scattered, points), scattered.h(points))


# ---- bad input -------------------------------------------------------------------------------


def test_a_model_of_another_world_is_refused():
    model = half_model()
    moved = casl.SafetyModel(
        sigma=model.sigma,
        centers=model.centers,
        theta=model.theta,
        bias=model.bias,
        dynamics="unicycle",
        barrier=model.points,
        info={"evidence": {"failures": [{"id": "r1", "contact": [0.5, 0.5]}]}},
    )
    with pytest.raises(InvalidConfig, match="another world"):
        verify(moved, half_world(), CONFIG)
    far = casl.SafetyModel(
        sigma=0.3, centers=[[40.0, 40.0]], theta=[1.0], bias=0.0, dynamics="unicycle"
    )
    with pytest.raises(InvalidConfig, match="off world 'half'"):
        verify(far, half_world(), CONFIG)


def test_a_model_of_other_dynamics_is_refused():
    model = casl.SafetyModel(sigma=0.3, centers=[[0.0, 0.0]], theta=[1.0], bias=0.0)
    with pytest.raises(InvalidConfig, match="unicycle"):
        verify(model, half_world(), CONFIG)


def test_a_cell_too_small_is_refused_with_the_memory_it_would_need():
    with pytest.raises(InvalidConfig, match=r"would need about [\d,]+ MB"):
        verify(half_model(0.1), casl.World.load("paper"), VerifyConfig(cell=0.002))  # reaches paper


def test_min_cell_larger_than_cell_is_refused():
    with pytest.raises(ValueError, match="must not exceed"):
        VerifyConfig(cell=0.05, min_cell=0.1)


# ---- CLI -------------------------------------------------------------------------------------


def test_cli_prints_the_summary_and_the_json(tmp_path, capsys):
    from casl.cli import main

    half_model().save(tmp_path / "m.json")
    half_world().save(tmp_path / "w.json")
    args = ["verify", str(tmp_path / "m.json"), "--world", str(tmp_path / "w.json")]
    args += ["--cell", "0.05", "--min-cell", "0.05", "--headings", "8"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "certified" in out and "false-safe area" in out
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "casl.verification/v1"


def test_cli_ends_quietly_when_its_reader_stops_early(tmp_path):
    """``casl verify --json | head``: the reader closes the pipe after a few bytes of a 1 MB
    document; the command stops with a closed pipe's exit code (141) and says nothing on stderr
    (no traceback, no error line)."""
    half_model().save(tmp_path / "m.json")
    half_world().save(tmp_path / "w.json")
    argv = [sys.executable, "-m", "casl", "verify", str(tmp_path / "m.json")]
    argv += ["--world", str(tmp_path / "w.json"), "--cell", "0.05", "--min-cell", "0.05"]
    argv += ["--headings", "8", "--json"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    assert proc.stdout.read(16).startswith(b'{"format"')  # more than a pipe holds is on its way
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == ""


def test_cli_bad_cell_is_one_line_and_exit_2(tmp_path):
    half_model().save(tmp_path / "m.json")
    argv = [sys.executable, "-m", "casl", "verify", str(tmp_path / "m.json"), "--world", "paper"]
    bad = subprocess.run([*argv, "--cell", "-1"], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--cell" in bad.stderr


def test_cli_refuses_a_grid_too_large_with_its_size(tmp_path, capsys):
    from casl.cli import main

    half_model(0.1).save(tmp_path / "m.json")  # its lattice reaches the floor of paper
    assert main(["verify", str(tmp_path / "m.json"), "--world", "paper", "--cell", "0.002"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "MB" in err


# ---- the bounds themselves -------------------------------------------------------------------


def random_model(rng: np.random.Generator) -> casl.SafetyModel:
    """Mixed-sign weights on two widths: no structure for the bounds to lean on."""
    centres = rng.uniform(-1.0, 1.0, (60, 2))
    widths = np.where(np.arange(60) < 45, 0.3, 0.12)
    return casl.SafetyModel(
        sigma=0.3,
        centers=centres,
        theta=rng.normal(0, 1, 60),
        bias=0.2,
        dynamics="unicycle",
        widths=widths,
        barrier=BarrierPoints.footprint(casl.Unicycle()),
    )


def _derivatives(model: casl.SafetyModel, p: np.ndarray) -> tuple[np.ndarray, ...]:
    """h, its Hessian (k, 2, 2) and third derivative (k, 2, 2, 2) at points, in closed form."""
    z = model.centers[None] - p[:, None]  # (k, c, 2): c_i - p
    s2 = model.kernel_widths**2
    w = np.exp(-(z**2).sum(-1) / (2 * s2)) * model.theta  # (k, c)
    eye = np.eye(2)
    hess = np.einsum("kc,kci,kcj->kij", w / s2**2, z, z) - np.einsum("kc,ij->kij", w / s2, eye)
    zzz = np.einsum("kci,kcj,kcl->kcijl", z, z, z)
    ze = (
        np.einsum("kci,jl->kcijl", z, eye)
        + np.einsum("kcj,il->kcijl", z, eye)
        + np.einsum("kcl,ij->kcijl", z, eye)
    )
    third = np.einsum("kc,kcijl->kijl", w / s2**3, zzz) - np.einsum("kc,kcijl->kijl", w / s2**2, ze)
    return model.h(p), hess, third


def lattice_model(rng: np.random.Generator) -> casl.SafetyModel:
    """Two widths, each on its own lattice as the learner places them
    (:func:`casl.core.kernel.lattice_centers`): the floor sums every centre by products."""
    from casl.core.kernel import lattice_centers

    walk = rng.uniform(-0.8, 0.8, (30, 2))
    wide, narrow = lattice_centers(walk, 0.3), lattice_centers(walk[:4], 0.12)
    widths = np.concatenate([np.full(len(wide), 0.3), np.full(len(narrow), 0.12)])
    return casl.SafetyModel(
        sigma=0.3,
        centers=np.vstack([wide, narrow]),
        theta=rng.normal(0, 1, len(widths)),
        bias=0.2,
        dynamics="unicycle",
        widths=widths,
        barrier=BarrierPoints.footprint(casl.Unicycle()),
    )


@pytest.mark.parametrize("centres", ["scattered", "lattice"])
def test_floor_bounds_hold_over_every_square(rng, centres):
    from casl.assessment.verification import _Floor

    model = random_model(rng) if centres == "scattered" else lattice_model(rng)
    f = 0.025
    floor = _Floor(model, np.array([-1.2, -1.2]), np.array([1.2, 1.2]), f)
    a = rng.integers(0, floor.shape[0], 3000)
    b = rng.integers(0, floor.shape[1], 3000)
    p = np.column_stack([floor.gx[a], floor.gy[b]]) + rng.uniform(-f / 2, f / 2, (3000, 2))
    h, hess, third = _derivatives(model, p)
    assert np.all(floor.hlo[a, b] <= h + 1e-12) and np.all(h <= floor.hhi[a, b] + 1e-12)
    assert np.all(np.linalg.norm(hess, 2, axis=(1, 2)) <= floor.hess[a, b] + 1e-9)
    angles = np.linspace(0, np.pi, 181)
    v = np.stack([np.cos(angles), np.sin(angles)], -1)
    cubic = np.abs(np.einsum("kijl,ai,aj,al->ka", third, v, v, v)).max(axis=1)
    assert np.all(cubic <= floor.third[a, b] + 1e-9)
    # The node values are h's own derivatives.
    node = np.column_stack([floor.gx[a], floor.gy[b]])
    h0, hess0, _ = _derivatives(model, node)
    assert np.allclose(floor.h[a, b], h0)
    assert np.allclose(floor.grad[a, b], model.grad(node))
    assert np.allclose(floor.hessian[a, b], hess0.reshape(-1, 4)[:, [0, 1, 3]])
    # Scattered centres are summed by tiles, those near each (the rest bounded by the tail);
    # the lattices' by products over every centre, with nothing left out.
    assert (floor.tail > 0) == (centres == "scattered")


def test_the_floors_sums_over_the_lattices_equal_its_sums_by_tiles(rng, monkeypatch):
    """Both ways give the same values to rounding, and the products' bounds are the tighter,
    by the tiles' tail."""
    import casl.assessment.verification.floor as floors

    model = lattice_model(rng)
    lo, hi, f = np.array([-1.5, -1.5]), np.array([1.5, 1.5]), 0.02
    products = floors._Floor(model, lo, hi, f)
    monkeypatch.setattr(floors, "_tensor_sums", lambda *args: None)
    tiles = floors._Floor(model, lo, hi, f)
    assert products.tail == 0 < tiles.tail
    for field in ("h", "grad", "hessian"):
        np.testing.assert_allclose(getattr(products, field), getattr(tiles, field), atol=1e-10)
    for field in ("third", "hess"):
        gap = getattr(tiles, field) - getattr(products, field)
        assert np.all(gap >= -1e-10) and np.all(gap <= 2 * tiles.tail + 1e-6)
    assert np.all(products.hlo >= tiles.hlo - 1e-10) and np.all(products.hhi <= tiles.hhi + 1e-10)


def test_a_gaussians_fourth_derivative_is_within_its_bound_and_the_bound_is_reached():
    """``FOURTH exp(-s^2 / 4)`` bounds the fourth directional derivative of ``exp(-|z|^2 / 2)``
    at distance ``s`` along every direction (by finite differences, not the Hermite formula the
    bound is derived from), and is reached within a thousandth (the constant is not loose)."""
    from casl.assessment.verification import FOURTH

    s = np.linspace(0.0, 7.0, 701)
    angles = np.linspace(0.0, np.pi, 361)
    u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    step = 1e-2
    weights = np.array([-1 / 6, 2, -13 / 2, 28 / 3, -13 / 2, 2, -1 / 6])  # 4th derivative, O(h^4)
    offsets = np.arange(-3, 4) * step
    z = np.stack([s, np.zeros_like(s)], axis=1)  # the Gaussian is round: one ray is enough
    pts = z[:, None, None, :] + offsets[None, None, :, None] * u[None, :, None, :]
    fourth = np.exp(-(pts**2).sum(axis=-1) / 2) @ weights / step**4  # (s, direction)
    ratio = np.abs(fourth).max(axis=1) / np.exp(-(s**2) / 4)
    assert ratio.max() <= FOURTH
    assert ratio.max() >= FOURTH * 0.999


@pytest.mark.parametrize("side, dth", [(0.05, 2 * np.pi / 16), (0.0125, 2 * np.pi / 64)])
@pytest.mark.parametrize("recovery", [None, 0.5, 3.0], ids=["linear", "gentler", "steeper"])
def test_each_rows_bound_holds_at_every_state_of_its_cell(side, dth, recovery, rng):
    """The rows' bounds hold for one class-K gain, and for the filter's two (a gentler or a
    steeper one below the level than ``alpha`` above it)."""
    from casl import verification as V

    model = random_model(rng)
    flt = casl.SafetyFilter(model)
    bp = model.points
    pts = V._Points(
        bp.anchors[:, 0].copy(), bp.rims.copy(), bp.learned.copy(), bp.rear_flags.copy()
    )
    u = V._candidates(flt.u_min, flt.u_max)
    a = V._Assist(
        flt.alpha, flt.level, flt.u_min, flt.u_max, pts, u, V._tail(model), recovery=recovery
    )
    floor = V._Floor(model, np.array([-2.0, -2.0]), np.array([2.0, 2.0]), 0.0125)
    pack = V._Pack(floor, (floor.f + side) / np.sqrt(2) + pts.ahead.max() * dth / 2)
    n = 300
    lo = np.column_stack([rng.uniform(-0.8, 0.8, (n, 2)), rng.uniform(-np.pi, np.pi - dth, n)])
    c = V._expand(pack, a, lo, side, dth)
    hlo, hhi = V._h_range(c, a)
    bound, _ = V._row_bounds(c, a, np.broadcast_to(u, (n, *u.shape)), hlo)  # (n, U, K)
    bound = bound.transpose(0, 2, 1)
    states = lo[:, None] + rng.random((n, 20, 3)) * np.array([side, side, dth])
    cc, d, _, h = V._rows(model, a, states.reshape(-1, 3))  # every row, used or not
    value = np.einsum("nkm,um->nku", cc, u) - d[..., None]  # (n * 20, K, U)
    worst = value.reshape(n, 20, *value.shape[1:]).min(axis=1)
    assert np.all(bound <= worst + 1e-9)
    assert np.mean(bound > worst - 1.0) > 0.2  # and not vacuous
    h = h.reshape(n, 20, -1)
    assert np.all(hlo <= h.min(axis=1) + 1e-9) and np.all(h.max(axis=1) <= hhi + 1e-9)


def test_square_bounds_cover_the_points_boxes(rng):
    from casl import verification as V

    model = random_model(rng)
    bp = model.points
    pts = V._Points(
        bp.anchors[:, 0].copy(), bp.rims.copy(), bp.learned.copy(), bp.rear_flags.copy()
    )
    side, dth = 0.05, 2 * np.pi / 16
    floor = V._Floor(model, np.array([-2.0, -2.0]), np.array([2.0, 2.0]), 0.0125)
    g = np.arange(-0.8, 0.8, side)
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    for t in (0, 5):
        lo = np.column_stack([xy, np.full(len(xy), -np.pi + t * dth)])
        sq = V._square_range(floor, pts, lo, side, dth)
        states = lo[:, None] + rng.random((len(lo), 12, 3)) * np.array([side, side, dth])
        h = model.h(
            (
                states[..., None, :2]
                + pts.ahead[:, None]
                * np.stack([np.cos(states[..., 2]), np.sin(states[..., 2])], -1)[..., None, :]
                + pts.rims
            ).reshape(-1, 2)
        ).reshape(len(lo), 12, -1)
        assert np.all(
            np.where(pts.learned, h.max(axis=1) <= sq + 1e-12, h.min(axis=1) >= sq - 1e-12)
        )


def test_without_the_dataset_the_recorded_contacts_margins_are_reported(paper_fit):
    model = paper_fit.model
    m = casl.margins(model)
    contacts = [f["contact"] for f in model.info["evidence"]["failures"]]
    assert set(m.values) == {"contact"}
    assert np.allclose(m.values["contact"], -model.h(np.array(contacts)))
    assert m.worst["contact"] is not None
    assert m.worst["contact"].margin == pytest.approx(m.values["contact"].min())


def test_threads_default_to_the_cores_where_no_affinity_is_known(monkeypatch):
    """macOS and Windows have no ``os.sched_getaffinity``: the default is the machine's cores,
    at most four; ``threads`` given is taken as it is."""
    import os

    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 16)
    assert VerifyConfig().workers == 4
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert VerifyConfig().workers == 1
    assert VerifyConfig(threads=6).workers == 6
