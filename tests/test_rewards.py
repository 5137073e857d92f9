"""Both reward rules keep the paper's contract r_f < 0 <= r_b < r_s."""

from __future__ import annotations

import pytest

from casl.core.errors import InvalidConfig
from casl.data.rewards import RewardConfig, clearance_reward, ranking_rewards, rewards_from_ratings


def test_clearance_rule_is_five_times_clearance():
    assert clearance_reward(0.2, failed=False).reward == pytest.approx(1.0)
    assert clearance_reward(0.2, failed=False).label == "safe"
    assert clearance_reward(0.01, failed=False).label == "semisafe"
    assert clearance_reward(0.3, failed=True) == clearance_reward(0.0, failed=True)
    assert clearance_reward(0.3, failed=True).reward == -0.5


def test_ranking_spreads_rewards_in_the_users_order():
    out = ranking_rewards(["a", "b", "c"], failures=["f"], comfortable_from=1)
    assert out["f"].label == "failure" and out["f"].reward < 0
    assert out["a"].label == "semisafe"
    assert out["b"].label == out["c"].label == "safe"
    assert out["a"].reward < out["b"].reward < out["c"].reward
    cfg = RewardConfig()
    assert out["a"].reward == pytest.approx(cfg.r_low)
    assert out["c"].reward == pytest.approx(cfg.r_high)


def test_ties_share_a_reward():
    out = ranking_rewards([["a", "b"], "c"])
    assert out["a"].reward == out["b"].reward < out["c"].reward


def test_single_run_gets_the_top_reward_when_comfortable():
    assert ranking_rewards(["a"])["a"].reward == pytest.approx(RewardConfig().r_high)
    assert ranking_rewards(["a"], comfortable_from=1)["a"].label == "semisafe"


def test_ratings_group_equal_ratings_and_split_at_threshold():
    out = rewards_from_ratings({"a": 1, "b": 3, "c": 3, "d": 5}, comfortable_from=3)
    assert out["a"].label == "semisafe"
    assert out["b"].label == out["c"].label == out["d"].label == "safe"
    assert out["b"].reward == out["c"].reward


def test_bad_ranking_is_refused():
    with pytest.raises(InvalidConfig, match="twice"):
        ranking_rewards(["a", "a"])
    with pytest.raises(InvalidConfig, match="comfortable_from"):
        ranking_rewards(["a"], comfortable_from=3)
    with pytest.raises(ValueError):
        RewardConfig(r_low=2.0, r_high=1.0)


def test_unranked_runs_are_placed_by_clearance_among_the_ranked():
    from casl.data.rewards import partial_ranking_rewards

    clearances = {"a": 0.1, "b": 0.5, "new": 0.3, "blind": None}
    out = partial_ranking_rewards(["a", "b"], clearances, failures=["f"], comfortable_from=1)
    order = sorted(clearances, key=lambda run: out[run].reward)
    assert order == ["blind", "a", "new", "b"]  # unknown clearance counts as the least safe
    assert out["blind"].label == out["a"].label == "semisafe"
    assert out["new"].label == out["b"].label == "safe"
    assert out["f"].label == "failure"


def test_no_ranking_yet_orders_by_clearance_all_safe():
    from casl.data.rewards import partial_ranking_rewards

    out = partial_ranking_rewards([], {"x": 0.4, "y": 0.2})
    assert out["y"].reward < out["x"].reward
    assert {r.label for r in out.values()} == {"safe"}


def test_partial_ranking_refuses_runs_it_cannot_place():
    from casl.data.rewards import partial_ranking_rewards

    with pytest.raises(InvalidConfig, match="no entry in clearances"):
        partial_ranking_rewards(["ghost"], {"a": 0.1})
    with pytest.raises(InvalidConfig, match="empty"):
        partial_ranking_rewards([[]], {"a": 0.1})
