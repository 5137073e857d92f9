"""Stored runs plus the ranking in force, as the labelled :class:`casl.Dataset` the fit sees.

1. *No ranking set and every successful run carries its own reward* (an imported dataset): every run
   keeps the label and reward it came with; a failure without one gets ``r_f``.
2. *Ratings, or no ranking at all* (the app, ``casl runs rate``):
:func:`casl.data.rewards.rating_rewards`,
   the app's rule. A rating is an absolute statement with a fixed reward; a successful run nobody
   rated counts as a 3; failures get ``r_f``; runs rated below the threshold (default 3) are
   ``semisafe``.
3. *An order set by a script* (:meth:`ProfileStore.set_ranking`): the ordinal rule,
   :func:`casl.data.rewards.partial_ranking_rewards`: successful runs are ordered by the ranking, and a
   successful run it leaves out is placed by its minimum clearance.

Before either, :func:`in_fit` leaves out the stopped and timed-out runs nobody rated: they are
stored and shown, not fitted.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from casl.core.errors import InvalidDemonstration
from casl.data.demonstrations import Dataset, Demonstration, Label
from casl.data.rewards import TOO_CLOSE_BELOW, RewardConfig, partial_ranking_rewards, rating_rewards
from casl.storage.records import Ranking
from casl.storage.runs import FIT_ONCE_RATED, decode_run, dynamics_clash


def number(rows: Sequence[dict[str, Any]]) -> None:
    """Give each row (every run of its world, in id order) the ``number`` the app shows it by,
    "Run 1" for the first run of its world."""
    seen: Counter[str | None] = Counter()
    for r in rows:
        seen[r["world"]] += 1
        r["number"] = seen[r["world"]]


def in_fit(rows: Sequence[Mapping[str, Any]], ranking: Ranking) -> list[Mapping[str, Any]]:
    """``rows`` without the stopped or timed-out runs (:data:`FIT_ONCE_RATED`) nobody has ranked
    or rated. A run the driver stopped, or that the time limit ended (held for minutes, say),
    reached neither the goal nor an obstacle: it is no evidence of safety (it may have stopped
    just short of a wall) nor of danger. It enters the fit once the user rates or ranks it, as a
    successful run at that place; such a run imported with its own reward keeps it."""
    ranked = {i for g in ranking.order for i in g}
    return [
        r
        for r in rows
        if not (
            r["outcome"] in FIT_ONCE_RATED
            and not r["failed"]
            and r["reward"] is None
            and r["id"] not in ranked
        )
    ]


def labels(
    rows: Sequence[Mapping[str, Any]], ranking: Ranking, cfg: RewardConfig
) -> dict[int, tuple[Label, float]]:
    """``{run id: (label, reward)}`` of ``rows`` (``id, failed, label, reward, clearance``, in id
    order) by the rule in the module docstring."""
    successes = [r for r in rows if not r["failed"]]
    if ranking.kind is None and all(r["reward"] is not None for r in successes):
        return {
            r["id"]: (r["label"], r["reward"]) if r["reward"] is not None else ("failure", cfg.r_f)
            for r in rows
        }
    present = {r["id"] for r in successes}
    if ranking.kind != "order":
        rated = {str(i): v for i, v in ranking.ratings.items() if i in present}
        given = rating_rewards(
            rated,
            [str(i) for i in sorted(present) if str(i) not in rated],
            [str(r["id"]) for r in rows if r["failed"]],
            too_close_below=ranking.comfortable_from or TOO_CLOSE_BELOW,
            order=[[str(i) for i in g] for g in ranking.order],
            config=cfg,
        )
        return {r["id"]: (given[str(r["id"])].label, given[str(r["id"])].reward) for r in rows}
    groups = [[i for i in g if i in present] for g in ranking.order]
    split = ranking.comfortable_from or 0
    kept = [
        (index < split, g) for index, g in enumerate(groups) if g
    ]  # a deleted run empties a group
    given = partial_ranking_rewards(
        [[str(i) for i in g] for _, g in kept],
        {str(r["id"]): r["clearance"] for r in successes},
        [str(r["id"]) for r in rows if r["failed"]],
        comfortable_from=sum(1 for semisafe, _ in kept if semisafe),
        config=cfg,
    )
    return {r["id"]: (given[str(r["id"])].label, given[str(r["id"])].reward) for r in rows}


def dataset(rows: Sequence[Mapping[str, Any]], ranking: Ranking, cfg: RewardConfig) -> Dataset:
    """The runs of ``rows`` (every ``demonstrations`` column plus ``states`` and ``controls``, in id
    order) as one :class:`casl.Dataset`: the dynamics they share, the commonest ``dt`` (runs with
    another keep their own), ``world``/``clearance``/``assist`` and the app's run ``number``
    (:func:`number`) as extra fields, ``rank`` from the ranking, labels and rewards from
    :func:`labels`; the runs' one world, if they share one, as the dataset's top-level
    ``world`` too, as a file of them names it (so :func:`casl.fit_config_for` chooses the same
    settings for the profile and for its export)."""
    if not rows:
        return Dataset(dt=0.1, demonstrations=[])
    first = rows[0]
    clash = dynamics_clash(rows, first["dynamics"], first["dynamics_params"])
    if clash is not None:
        r = clash
        raise InvalidDemonstration(
            f"uses {r['dynamics']} {r['dynamics_params']} but run {first['name']!r} "
            f"{first['dynamics']} {first['dynamics_params']}; pick one world",
            demonstration=r["name"],
            field="dynamics",
        )
    dt = Counter(r["dt"] for r in rows).most_common(1)[0][0]
    given = labels(rows, ranking, cfg)
    position = {i: index for index, g in enumerate(ranking.order) for i in g}
    demos = []
    for r in rows:
        label, reward = given[r["id"]]
        extras = json.loads(r["extra"])
        for key in ("world", "clearance", "number"):
            if r.get(key) is not None:
                extras[key] = r[key]
        if r["assist"] is not None:
            extras["assist"] = bool(r["assist"])
        states, controls = decode_run(r)
        demos.append(
            Demonstration(
                id=r["name"],
                label=label,
                reward=reward,
                states=states,
                controls=controls,
                dt=None if r["dt"] == dt else r["dt"],
                rank=position.get(r["id"]) if ranking.kind is not None else r["rank"],
                outcome=r["outcome"],
                metadata=json.loads(r["metadata"]),
                **extras,
            )
        )
    worlds = {r["world"] for r in rows}
    named = {"world": next(iter(worlds))} if len(worlds) == 1 and None not in worlds else {}
    return Dataset(
        dynamics=first["dynamics"],
        dynamics_params=json.loads(first["dynamics_params"]),
        dt=dt,
        demonstrations=demos,
        **named,
    )
