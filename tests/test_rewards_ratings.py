"""The app's rule, :func:`casl.rating_rewards`: a rating is an absolute statement."""

from __future__ import annotations

import pytest

import casl
from casl.core.errors import InvalidConfig
from casl.data.rewards import RATINGS, RewardConfig, rating_reward, rating_rewards


def test_each_rating_has_a_fixed_reward_from_r_low_to_r_high():
    cfg = RewardConfig()
    assert [rating_reward(r) for r in RATINGS] == pytest.approx([0.1, 0.45, 0.8, 1.15, 1.5])
    assert rating_reward(1, cfg) == cfg.r_low and rating_reward(5, cfg) == cfg.r_high
    alone = rating_rewards({"run-1": 2})
    assert alone["run-1"].reward == pytest.approx(0.45)  # a lone rating does not take the top


def test_a_run_rated_too_close_stays_below_an_unrated_run_and_counts_as_too_close():
    out = rating_rewards({"run-1": 2}, unrated=["run-6"], failures=["run-3"])
    assert out["run-1"].label == "semisafe"  # the default threshold follows the scale's words
    assert out["run-6"].label == "safe"
    assert out["run-1"].reward < out["run-6"].reward == pytest.approx(rating_reward(3))
    assert out["run-3"] == casl.RunReward("failure", -0.5)
    nothing_close = rating_rewards({"run-1": 2}, unrated=["run-6"], too_close_below=1)
    assert nothing_close["run-1"].label == "safe"
    assert nothing_close["run-1"].reward < nothing_close["run-6"].reward


@pytest.mark.parametrize("threshold", RATINGS)
def test_semisafe_rewards_stay_below_safe_ones_whatever_the_threshold(threshold):
    ratings = {f"r{k}{i}": k for k in RATINGS for i in range(3)}
    order = [[f"r{k}{i}"] for k in RATINGS for i in range(3)]
    out = rating_rewards(ratings, ["u"], too_close_below=threshold, order=order)
    semisafe = [v.reward for v in out.values() if v.label == "semisafe"]
    safe = [v.reward for v in out.values() if v.label == "safe"]
    assert not semisafe or max(semisafe) < min(safe)
    assert all(out[f"r{k}0"].reward < out[f"r{k}1"].reward < out[f"r{k}2"].reward for k in RATINGS)
    step = rating_reward(2) - rating_reward(1)
    assert all(
        abs(out[f"r{k}{i}"].reward - rating_reward(k)) <= step / 4 + 1e-9
        for k in RATINGS
        for i in range(3)
    )


def test_an_order_between_runs_of_different_ratings_changes_nothing():
    plain = rating_rewards({"a": 2, "b": 4})
    assert rating_rewards({"a": 2, "b": 4}, order=[["b"], ["a"]]) == plain


def test_bad_ratings_are_refused():
    with pytest.raises(InvalidConfig, match="a rating is one of"):
        rating_rewards({"a": 6})
    with pytest.raises(InvalidConfig, match="too_close_below"):
        rating_rewards({"a": 2}, too_close_below=0)
    with pytest.raises(InvalidConfig, match="twice"):
        rating_rewards({"a": 2}, unrated=["a"])


def test_the_app_rule_is_public():
    assert "rating_rewards" in casl.__all__ and casl.rating_rewards is rating_rewards
