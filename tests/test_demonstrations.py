"""The data contract: valid runs round-trip, every kind of bad run is refused by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

import casl
from casl.core.errors import InvalidDemonstration, InvalidFile


def _doc(**overrides):
    demo = {
        "id": "run-1",
        "label": "safe",
        "reward": 1.2,
        "states": [[0.0, 0.0], [0.1, 0.0], [0.2, 0.1]],
        "controls": [[1.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
    }
    demo.update(overrides)
    return {
        "format": "casl.dataset/v1",
        "dynamics": "single_integrator",
        "dt": 0.1,
        "demonstrations": [demo],
    }


def test_dataset_file_round_trip_is_exact(tmp_path, paper_data):
    path = tmp_path / "data.json"
    paper_data.save(path)
    again = casl.load_dataset(path)
    assert [d.id for d in again.demonstrations] == [d.id for d in paper_data.demonstrations]
    for a, b in zip(again.demonstrations, paper_data.demonstrations, strict=True):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.controls, b.controls)
        assert (a.label, a.reward) == (b.label, b.reward)


def test_extra_fields_are_kept():
    doc = _doc(comment="windy day")
    doc["recorded_by"] = "lab-3"
    ds = casl.Dataset.from_json_dict(doc)
    assert ds.to_json_dict()["recorded_by"] == "lab-3"
    assert ds.demonstrations[0].model_extra["comment"] == "windy day"


@pytest.mark.parametrize(
    ("overrides", "field", "message"),
    [
        ({"states": [[0.0, float("nan")], [0.1, 0.0], [0.2, 0.1]]}, "states", "NaN or infinite"),
        (
            {"controls": [[float("inf"), 0.0], [1.0, 1.0], [0.0, 0.0]]},
            "controls",
            "NaN or infinite",
        ),
        ({"controls": [[1.0, 0.0], [1.0, 1.0]]}, "controls", "2 controls for 3 states"),
        ({"states": [[0.0, 0.0]], "controls": [[0.0, 0.0]]}, "states", "at least 2 samples"),
        ({"dt": 0.0}, "dt", "must be positive"),
        ({"dt": -0.1}, "dt", "must be positive"),
        ({"label": "failure", "reward": 0.0}, "reward", "negative reward"),
        ({"label": "safe", "reward": -0.1}, "reward", "reward >= 0"),
        # 3-D states make a 3-D single integrator (issue 28): its 2-column controls are refused
        ({"states": [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.1, 1.0]]}, "controls", "needs 3"),
        ({"states": "abc"}, "states", "list"),
        ({"states": [[0, 0], [1]], "controls": [[0, 0], [0, 0]]}, "states", "equal-length"),
    ],
)
def test_bad_demonstration_is_refused_naming_run_and_field(overrides, field, message):
    with pytest.raises(InvalidDemonstration) as info:
        casl.Dataset.from_json_dict(_doc(**overrides))
    assert info.value.demonstration == "run-1"
    assert info.value.field == field
    assert message in str(info.value)
    assert "run-1" in str(info.value)


def test_semisafe_reward_must_stay_below_safe_rewards():
    doc = _doc()
    doc["demonstrations"].append(
        {**doc["demonstrations"][0], "id": "run-2", "label": "semisafe", "reward": 1.5}
    )
    with pytest.raises(InvalidDemonstration, match="r_b < r_s") as info:
        casl.Dataset.from_json_dict(doc)
    assert info.value.demonstration == "run-2"


def test_duplicate_ids_are_refused():
    doc = _doc()
    doc["demonstrations"].append(dict(doc["demonstrations"][0]))
    with pytest.raises(InvalidDemonstration, match="used twice"):
        casl.Dataset.from_json_dict(doc)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "is not JSON"),
        ("[]", "JSON object"),
        (json.dumps({"format": "casl.model/v1"}), "casl.dataset/v1"),
        (json.dumps({**_doc(), "dt": "fast"}), "'dt'"),
        (json.dumps({**_doc(), "dynamics": "bicycle"}), "unknown dynamics"),
    ],
)
def test_bad_files_are_refused_with_a_message(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InvalidFile, match=message):
        casl.load_dataset(path)


def test_missing_file_says_so(tmp_path):
    with pytest.raises(InvalidFile, match="cannot read"):
        casl.load_dataset(tmp_path / "nope.json")


def test_samples_are_read_only(paper_data):
    with pytest.raises(ValueError):
        paper_data.demonstrations[0].states[0, 0] = 5.0


@pytest.mark.parametrize(
    "build",
    [
        lambda: casl.Dataset(dt=0.1, demonstrations=[{"id": "r", "label": "safe", "reward": 1.0}]),
        lambda: casl.Dataset(dt=-1.0),
        lambda: casl.Dataset(dt=0.1, dynamics="bicycle"),
        lambda: casl.Dataset(dt=0.1, dynamics_params={"u_min": [-1, -1, -1]}),
        lambda: casl.Demonstration(id="r", label="safe", reward=-1.0, states=np.zeros((3, 2))),
        lambda: casl.Demonstration(id="r", label="crashed", reward=-1.0, states=np.zeros((3, 2))),
    ],
)
def test_every_way_of_building_a_bad_dataset_raises_a_casl_error(build):
    from pydantic import ValidationError

    with pytest.raises(casl.CaslError) as info:
        build()
    assert not isinstance(info.value, ValidationError)  # casl's words, not pydantic's


def test_research_label_aliases_are_read_as_casl_labels():
    ds = casl.Dataset(
        dt=0.1,
        demonstrations=[
            {"id": "a", "label": "unsafe", "reward": -0.5, "states": [[0, 0], [0.1, 0]]},
            {"id": "b", "label": "daring", "reward": 0.1, "states": [[0, 1], [0.1, 1]]},
        ],
    )
    assert [d.label for d in ds.demonstrations] == ["failure", "semisafe"]


def test_controls_left_out_come_from_finite_differences_and_say_so():
    states = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.05], [0.3, 0.1, 0.05]])
    ds = casl.Dataset(
        dt=0.1, demonstrations=[{"id": "a", "label": "safe", "reward": 1.0, "states": states}]
    )
    demo = ds.demonstrations[0]
    np.testing.assert_allclose(demo.controls, [[1.0, 0.0, 0.5], [2.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    assert demo.metadata["controls"] == "finite differences of the states"
    again = casl.Dataset.from_json_dict(ds.to_json_dict())  # written out explicitly
    np.testing.assert_array_equal(again.demonstrations[0].controls, demo.controls)
