"""Where a run's one safety reward comes from.

Three rules, all keeping the paper's contract ``r_f < 0 <= r_b < r_s``:

* :func:`clearance_reward` - the paper's rule for scripted data: a successful run's reward is
  ``scale`` (5) times its minimum clearance to the obstacles; every failure gets ``r_f`` (-0.5).
* :func:`ranking_rewards` - a user's own ranking: failures get ``r_f``; the successful runs, ordered
  from least to most safe *as the user felt them*, get rewards spread evenly from ``r_low`` to
  ``r_high`` (ties share a reward). Runs the user placed below their "too close for me" threshold are
  ``semisafe``, the rest ``safe``. The learner then asks ``h >= reward`` on each run, so the user's
  order becomes the order of ``h``'s level sets. :func:`partial_ranking_rewards` first places the
  successful runs the user left out of the ranking, by their minimum clearance.
  :func:`compare_in_order` applies the answer to "which felt safer?" to a ranking (ties allowed).
  This ordinal rule is for scripts and research: a lone rated run takes the top reward whatever its
  rating, so it is not what the app uses.
* :func:`rating_rewards` - the app's rule (and ``casl runs rate``'s): a rating is an absolute
  statement. Rating ``k`` of 1..5 ("far too close" .. "relaxed", :data:`RATING_WORDS`) gets the
  fixed reward ``r_low + (r_high - r_low) (k - 1) / 4``; a successful run nobody rated counts as a
  3 (:data:`UNRATED_AS`), so nothing rated 1 or 2 ends above it; runs rated below ``too_close_below``
  (default 3: the words of 1 and 2 say "too close") are ``semisafe``. Answers to "which felt
  safer?" between runs of one rating spread them within a quarter step of its reward, never past
  another rating's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from casl.core.errors import InvalidConfig
from casl.data.demonstrations import Label

T = TypeVar("T")

RATINGS = (1, 2, 3, 4, 5)
RATING_WORDS = {1: "far too close", 2: "too close", 3: "all right", 4: "comfortable", 5: "relaxed"}
TOO_CLOSE_BELOW = 3  # the default threshold: ratings 1 and 2 read "too close"
UNRATED_AS = 3  # a successful run nobody rated counts as this rating


class RewardConfig(BaseModel):
    """Reward scale of the ranking rule; defaults match the paper's value range."""

    model_config = ConfigDict(frozen=True)

    r_f: float = Field(default=-0.5, lt=0, description="reward of every failed run")
    r_low: float = Field(default=0.1, ge=0, description="reward of the least safe successful run")
    r_high: float = Field(default=1.5, gt=0, description="reward of the safest successful run")

    @model_validator(mode="after")
    def _ordered(self) -> RewardConfig:
        if not self.r_low < self.r_high:
            raise ValueError("r_low must be below r_high")
        return self


@dataclass(frozen=True)
class RunReward:
    """The label and reward one run gets."""

    label: Label
    reward: float


def clearance_reward(
    min_clearance: float,
    failed: bool,
    *,
    scale: float = 5.0,
    r_f: float = -0.5,
    semisafe_below: float = 0.05,
) -> RunReward:
    """The paper's rule: ``scale * min_clearance`` for a success, ``r_f`` for a failure.

    A success whose clearance is below ``semisafe_below`` is labelled ``semisafe``.
    """
    if failed:
        return RunReward("failure", r_f)
    clearance = max(0.0, float(min_clearance))
    return RunReward("semisafe" if clearance < semisafe_below else "safe", scale * clearance)


def ranking_rewards(
    order: Sequence[Sequence[str] | str],
    failures: Sequence[str] = (),
    *,
    comfortable_from: int | None = None,
    config: RewardConfig | None = None,
) -> dict[str, RunReward]:
    """Rewards from a user's ranking (see the module docstring).

    ``order`` lists successful run ids from least to most safe; an entry may be a group of ids the
    user rated equal. ``comfortable_from`` is the index in ``order`` of the first entry the user
    felt comfortable with: entries before it are ``semisafe``, from it on ``safe`` (``None``: all
    safe; ``0``: all safe; ``len(order)``: all semisafe).
    """
    cfg = config or RewardConfig()
    groups = [[item] if isinstance(item, str) else list(item) for item in order]
    split = 0 if comfortable_from is None else comfortable_from
    if not 0 <= split <= len(groups):
        raise InvalidConfig(f"comfortable_from must lie in 0..{len(groups)}, got {split}")
    seen: set[str] = set()
    for run_id in [*failures, *(i for g in groups for i in g)]:
        if run_id in seen:
            raise InvalidConfig(f"run {run_id!r} appears twice in the ranking")
        seen.add(run_id)
    out = {run_id: RunReward("failure", cfg.r_f) for run_id in failures}
    n = len(groups)
    for index, group in enumerate(groups):
        share = index / (n - 1) if n > 1 else (1.0 if split == 0 else 0.0)
        reward = cfg.r_low + (cfg.r_high - cfg.r_low) * share
        label: Label = "semisafe" if index < split else "safe"
        for run_id in group:
            out[run_id] = RunReward(label, reward)
    return out


def rewards_from_ratings(
    ratings: Mapping[str, int],
    failures: Sequence[str] = (),
    *,
    comfortable_from: int,
    config: RewardConfig | None = None,
) -> dict[str, RunReward]:
    """Rewards from ratings (higher = felt safer; equal ratings tie): runs rated below
    ``comfortable_from`` are ``semisafe``."""
    levels = sorted(set(ratings.values()))
    groups = [[run for run, r in ratings.items() if r == level] for level in levels]
    split = sum(1 for level in levels if level < comfortable_from)
    return ranking_rewards(groups, failures, comfortable_from=split, config=config)


def rating_reward(rating: int, config: RewardConfig | None = None) -> float:
    """The fixed reward of ``rating`` (1..5): ``r_low`` for a 1 up to ``r_high`` for a 5."""
    cfg = config or RewardConfig()
    if rating not in RATINGS:
        raise InvalidConfig(f"a rating is one of {RATINGS}, got {rating!r}")
    return cfg.r_low + (cfg.r_high - cfg.r_low) * (rating - 1) / (len(RATINGS) - 1)


def rating_rewards(
    ratings: Mapping[str, int],
    unrated: Sequence[str] = (),
    failures: Sequence[str] = (),
    *,
    too_close_below: int = TOO_CLOSE_BELOW,
    order: Sequence[Sequence[str]] = (),
    config: RewardConfig | None = None,
) -> dict[str, RunReward]:
    """The app's rule (module docstring): rated runs get their rating's fixed reward, ``unrated``
    successful runs that of a :data:`UNRATED_AS`, ``failures`` ``r_f``; a run rated (or counted)
    below ``too_close_below`` (1: nothing is too close) is ``semisafe``.

    ``order`` (groups of rated run ids, least safe first, from "which felt safer?" answers) spreads
    the runs of one rating evenly over their reward +- a quarter of a rating step, in its order;
    rated runs it leaves out keep the rating's reward."""
    cfg = config or RewardConfig()
    if too_close_below not in RATINGS:
        raise InvalidConfig(
            f"too_close_below is one of {RATINGS} (1: nothing is too close), got {too_close_below!r}"
        )
    seen: set[str] = set()
    for run_id in [*failures, *unrated, *ratings]:
        if run_id in seen:
            raise InvalidConfig(f"run {run_id!r} appears twice")
        seen.add(run_id)
    quarter = (rating_reward(2, cfg) - rating_reward(1, cfg)) / 4
    offset: dict[str, float] = {}
    for level in set(ratings.values()):
        groups = [[i for i in g if ratings.get(i) == level] for g in order]
        groups = [g for g in groups if g]
        for index, group in enumerate(groups):
            share = 2 * index / (len(groups) - 1) - 1 if len(groups) > 1 else 0.0
            offset.update(dict.fromkeys(group, quarter * share))
    out = {run_id: RunReward("failure", cfg.r_f) for run_id in failures}
    for run_id, rating in [*((i, UNRATED_AS) for i in unrated), *ratings.items()]:
        label: Label = "semisafe" if rating < too_close_below else "safe"
        out[run_id] = RunReward(
            label, round(rating_reward(rating, cfg) + offset.get(run_id, 0.0), 9)
        )
    return out


def partial_ranking_rewards(
    order: Sequence[Sequence[str] | str],
    clearances: Mapping[str, float | None],
    failures: Sequence[str] = (),
    *,
    comfortable_from: int = 0,
    config: RewardConfig | None = None,
) -> dict[str, RunReward]:
    """:func:`ranking_rewards` of a ranking that may leave successful runs out.

    ``clearances`` maps every successful run, ranked or not, to its minimum clearance [m] (None:
    unknown, counted as the lowest); ``order`` and ``comfortable_from`` are as for
    :func:`ranking_rewards`. A run missing from ``order`` is placed before ranked group ``p``, where
    ``p`` is the number of groups whose mean clearance is below its own; unranked runs among
    themselves by clearance (ties keep the order of ``clearances``). It is ``semisafe`` if it lands
    before group ``comfortable_from``. With no groups at all the runs are ordered by clearance and
    all ``safe``.
    """
    groups = [[item] if isinstance(item, str) else list(item) for item in order]
    if not 0 <= comfortable_from <= len(groups):
        raise InvalidConfig(
            f"comfortable_from must lie in 0..{len(groups)}, got {comfortable_from}"
        )
    if any(not g for g in groups):
        raise InvalidConfig("a ranking group is empty")
    missing = next((i for g in groups for i in g if i not in clearances), None)
    if missing is not None:
        raise InvalidConfig(f"ranked run {missing!r} has no entry in clearances")

    def clearance(run_id: str) -> float:
        c = clearances[run_id]
        return -math.inf if c is None else c

    ranked = {i for g in groups for i in g}
    means = [float(np.mean([clearance(i) for i in g])) for g in groups]
    unranked = sorted((i for i in clearances if i not in ranked), key=clearance)
    place = {i: sum(1 for m in means if m < clearance(i)) for i in unranked}
    merged: list[list[str]] = []
    merged_split = 0
    for index in range(len(groups) + 1):
        for i in unranked:
            if place[i] == index:
                merged.append([i])
                merged_split += index < comfortable_from
        if index < len(groups):
            merged.append(groups[index])
            merged_split += index < comfortable_from
    return ranking_rewards(merged, failures, comfortable_from=merged_split, config=config)


Answer = Literal["A", "B", "about the same"]


def compare_in_order(order: Sequence[Sequence[T]], a: T, b: T, answer: Answer) -> list[list[T]]:
    """A ranking (groups of run ids from least to most safe; a group is a tie) after the answer
    to "which felt safer, A or B?": ``about the same`` puts ``b`` in ``a``'s group; ``A`` (or
    ``B``) moves the run said to be safer just above the other, unless it is above it already.
    Every other run keeps its place; groups left empty go."""
    groups = [list(g) for g in order]
    where = {run: i for i, g in enumerate(groups) for run in g}
    missing = [run for run in (a, b) if run not in where]
    if missing or a == b:
        raise InvalidConfig(
            f"a comparison needs two different ranked runs; {missing or [a]} "
            + ("are not in the ranking" if missing else "is compared with itself")
        )
    if answer not in ("A", "B", "about the same"):
        raise InvalidConfig(f"the answer is 'A', 'B' or 'about the same', got {answer!r}")
    if answer == "about the same":
        if where[a] != where[b]:
            groups[where[b]].remove(b)
            groups[where[a]].append(b)
        return [g for g in groups if g]
    safer, other = (a, b) if answer == "A" else (b, a)
    if where[safer] > where[other]:
        return groups
    groups[where[safer]].remove(safer)
    groups.insert(where[other] + 1, [safer])
    return [g for g in groups if g]
