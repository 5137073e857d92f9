import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from casl.core.errors import InvalidFile, InvalidWorld
from casl.data.world import WORLDS_DIR, World, list_worlds
from casl.simulation.sim import WheelchairConfig


def make_world(**overrides):
    data = {
        "format": "casl.world/v1",
        "name": "test",
        "bounds": [0.0, 10.0, 0.0, 6.0],
        "obstacles": [],
        "starts": [{"x": 1.0, "y": 1.0, "heading": 0.0}],
        "goal": {"center": [9.0, 5.0], "radius": 0.5},
    }
    data.update(overrides)
    return World.from_json_dict(data)


def test_bundled_worlds_are_listed():
    assert {"paper", "doorway", "cluttered"} <= set(list_worlds())


@pytest.mark.parametrize("name", list_worlds())
def test_every_world_file_loads_and_the_chair_fits_at_every_start(name):
    world = World.load(name)
    assert world.name == name
    assert world.to_json_dict()["format"] == "casl.world/v1"
    radius = WheelchairConfig().radius
    starts = np.array([[s.x, s.y] for s in world.starts])
    assert np.all(world.obstacle_distance(starts, radius) > 0.1)
    assert world.obstacle_distance([world.goal.center], radius)[0] > 0
    assert not np.any(world.in_goal(starts))


def test_load_by_path_equals_load_by_name():
    assert World.load(WORLDS_DIR / "doorway.json") == World.load("doorway")


def test_doorway_gap_fits_the_chair_with_little_to_spare():
    world = World.load("doorway")
    radius = WheelchairConfig().radius
    centre_of_gap = world.clearance([[4.0, 3.0]])[0]
    assert radius < centre_of_gap < radius + 0.25


def test_circle_clearance_is_the_distance_to_its_surface():
    world = make_world(obstacles=[{"kind": "circle", "center": [5.0, 3.0], "radius": 1.0}])
    points = [[7.0, 3.0], [5.0, 4.0], [5.0, 3.0], [5.6, 3.8]]
    np.testing.assert_allclose(world.clearance(points), [1.0, 0.0, -1.0, 0.0], atol=1e-12)


def test_negative_inside_a_rotated_rectangle_and_exact_at_its_corner():
    # a 2 x 1 rectangle turned by 90 degrees: it spans x in [4.5, 5.5], y in [2, 4]
    world = make_world(
        obstacles=[
            {"kind": "rectangle", "center": [5.0, 3.0], "size": [2.0, 1.0], "angle": math.pi / 2}
        ]
    )
    points = [[5.0, 3.0], [5.0, 3.9], [6.5, 3.0], [5.0, 4.8], [6.5, 4.5]]
    np.testing.assert_allclose(
        world.clearance(points), [-0.5, -0.1, 1.0, 0.8, math.hypot(1.0, 0.5)], atol=1e-12
    )


def test_wall_has_thickness_and_flat_ends():
    world = make_world(
        obstacles=[{"kind": "wall", "start": [2.0, 3.0], "end": [6.0, 3.0], "thickness": 0.2}]
    )
    points = [[4.0, 3.5], [4.0, 3.0], [7.0, 3.0], [7.0, 4.1], [2.0, 3.1]]
    np.testing.assert_allclose(
        world.clearance(points), [0.4, -0.1, 1.0, math.hypot(1.0, 1.0), 0.0], atol=1e-12
    )


def test_floor_edges_count_as_obstacles():
    world = make_world()
    points = [[1.0, 3.0], [5.0, 5.5], [-1.0, 3.0], [11.0, 7.0]]
    np.testing.assert_allclose(
        world.clearance(points), [1.0, 0.5, -1.0, -math.hypot(1.0, 1.0)], atol=1e-12
    )


def test_clearance_matches_brute_force_distance_to_a_rotated_rectangle():
    angle, cx, cy, length, width = 0.4, 5.0, 3.0, 1.6, 0.7
    world = make_world(
        bounds=[-10.0, 20.0, -10.0, 20.0],
        obstacles=[
            {"kind": "rectangle", "center": [cx, cy], "size": [length, width], "angle": angle}
        ],
    )
    s = np.linspace(-0.5, 0.5, 4001)
    edges = np.concatenate(
        [
            np.column_stack([s * length, np.full_like(s, width / 2)]),
            np.column_stack([s * length, np.full_like(s, -width / 2)]),
            np.column_stack([np.full_like(s, length / 2), s * width]),
            np.column_stack([np.full_like(s, -length / 2), s * width]),
        ]
    )
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    boundary = edges @ rot.T + [cx, cy]
    points = np.random.default_rng(0).uniform([3.0, 1.0], [7.0, 5.0], (300, 2))
    brute = np.min(np.linalg.norm(points[:, None] - boundary[None], axis=2), axis=1)
    signed = world.clearance(points)
    np.testing.assert_allclose(np.abs(signed), brute, atol=1e-3)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 11), st.floats(-1, 9)), min_size=2, max_size=20))
def test_clearance_is_vectorised_and_one_lipschitz(points):
    world = World.load("cluttered")
    p = np.array(points)
    together = world.clearance(p)
    one_by_one = np.array([world.clearance(q[None])[0] for q in p])
    np.testing.assert_allclose(together, one_by_one, atol=1e-12)
    gaps = np.abs(together[:, None] - together[None])
    assert np.all(gaps <= np.linalg.norm(p[:, None] - p[None], axis=2) + 1e-9)


def test_in_goal():
    world = make_world()
    assert world.in_goal([[9.0, 5.0], [9.4, 5.0], [9.6, 5.0]]).tolist() == [True, True, False]


def test_save_and_load_round_trip(tmp_path):
    world = World.load("cluttered")
    world.save(tmp_path / "copy.json")
    assert World.load(tmp_path / "copy.json") == world


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (
            {"obstacles": [{"kind": "circle", "center": [5, 3], "radius": -1}]},
            "obstacles[0].radius",
        ),
        (
            {
                "obstacles": [
                    {"kind": "circle", "center": [5, 3], "radius": 1},
                    {"kind": "blob", "center": [1, 1]},
                ]
            },
            "obstacles[1]",
        ),
        (
            {"obstacles": [{"kind": "wall", "start": [1, 1], "end": [1, 1], "thickness": 0.1}]},
            "obstacles[0]",
        ),
        (
            {"obstacles": [{"kind": "rectangle", "center": [5, 3], "size": [1, 0]}]},
            "obstacles[0].size[1]",
        ),
        ({"bounds": [0, -1, 0, 6]}, "bounds"),
        ({"starts": []}, "starts"),
        ({"starts": [{"x": 5.0, "y": 3.0}]}, "starts[0]"),
        ({"goal": {"center": [9, 5]}}, "goal.radius"),
        ({"format": "casl.world/v0"}, "format"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_malformed_world_names_the_field(change, field):
    data = {
        "format": "casl.world/v1",
        "name": "bad",
        "bounds": [0.0, 10.0, 0.0, 6.0],
        "obstacles": [{"kind": "circle", "center": [5.0, 3.0], "radius": 1.0}],
        "starts": [{"x": 1.0, "y": 1.0}],
        "goal": {"center": [9.0, 5.0], "radius": 0.5},
    }
    data.update(change)
    with pytest.raises(InvalidWorld) as caught:
        World.from_json_dict(data)
    assert caught.value.field == field
    assert f"field {field!r}" in str(caught.value)
    assert isinstance(caught.value, InvalidFile) and isinstance(caught.value, ValueError)


def test_a_bad_world_file_says_what_is_wrong(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(InvalidWorld, match="not JSON"):
        World.load(path)
    path.write_text(json.dumps({"format": "casl.world/v1", "name": "x"}))
    with pytest.raises(InvalidWorld, match="field 'bounds'"):
        World.load(path)


def test_unknown_world_name_lists_the_bundled_ones():
    with pytest.raises(InvalidWorld, match="paper"):
        World.load("atlantis")


def test_bundled_worlds_are_package_data_of_casl():
    import casl

    package = Path(casl.__file__).resolve().parent
    assert Path(str(WORLDS_DIR)).resolve() == package / "worlds"
    assert all((WORLDS_DIR / f"{name}.json").is_file() for name in list_worlds())


@pytest.mark.parametrize(
    ("fit", "message"),
    [({"sigmaa": 0.3}, "sigmaa (world bad)"), ({"sigma": -0.3}, "sigma (world bad)")],
)
def test_a_worlds_fit_block_is_data_checked_where_the_fit_config_is_chosen(fit, message):
    """The world loads (it knows nothing of the learner); :func:`casl.fit_config_for` refuses the
    overrides, naming the key and the world."""
    import casl

    data = {
        "format": "casl.world/v1",
        "name": "bad",
        "bounds": [0.0, 10.0, 0.0, 6.0],
        "starts": [{"x": 1.0, "y": 1.0}],
        "goal": {"center": [9.0, 5.0], "radius": 0.5},
        "fit": fit,
    }
    world = World.from_json_dict(data)
    assert world.fit == fit
    with pytest.raises(casl.InvalidConfig, match=re.escape(message)):
        casl.fit_config_for(None, world)


@pytest.mark.parametrize("name", list_worlds())
def test_every_bundled_worlds_fit_block_is_a_valid_fit_config(name):
    import casl

    chosen = casl.fit_config_for(None, name)
    assert all(getattr(chosen.config, k) == v for k, v in World.load(name).fit.items())
