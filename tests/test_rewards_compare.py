"""casl.data.rewards.compare_in_order: the answer to "which felt safer?" entering a ranking."""

from __future__ import annotations

import pytest

from casl.core.errors import InvalidConfig
from casl.data.rewards import compare_in_order, ranking_rewards

ORDER = [["a"], ["b", "c"], ["d"]]


def test_about_the_same_makes_a_tie_and_keeps_the_others():
    assert compare_in_order(ORDER, "a", "d", "about the same") == [["a", "d"], ["b", "c"]]
    assert compare_in_order(ORDER, "b", "c", "about the same") == ORDER
    rewards = ranking_rewards(compare_in_order(ORDER, "d", "a", "about the same"))
    assert rewards["a"] == rewards["d"]


def test_the_run_felt_safer_moves_just_above_the_other_unless_it_is_already():
    assert compare_in_order(ORDER, "a", "c", "A") == [["b", "c"], ["a"], ["d"]]
    assert compare_in_order(ORDER, "b", "c", "B") == [["a"], ["b"], ["c"], ["d"]]  # tie split
    assert compare_in_order(ORDER, "d", "a", "A") == ORDER  # d is above a already
    r = ranking_rewards(compare_in_order(ORDER, "a", "c", "A"))
    assert r["a"].reward > r["c"].reward and r["d"].reward > r["a"].reward


@pytest.mark.parametrize(
    "a, b, answer, message",
    [("a", "x", "A", "not in the ranking"), ("a", "a", "A", "itself"), ("a", "b", "C", "answer")],
)
def test_a_bad_comparison_is_one_clear_invalid_config(a, b, answer, message):
    with pytest.raises(InvalidConfig, match=message):
        compare_in_order(ORDER, a, b, answer)
