"""Verify the learned safety per world: time, certified share, false-safe area, before and after
the whole chair.

    python bench/verify.py [--worlds paper doorway cluttered tests/data/worlds/hallway.json]
                           [--runs 12] [--seed 0] [--cell 0.05] [--json OUT.json]

For each world: :func:`casl.scripted_dataset` (12 runs, all four styles, crashes included),
fitted twice with ``casl.fit`` on :func:`casl.fit_config_for`'s settings: *before*, one look-ahead
point (``barrier="lookahead"``, the fit before the whole-chair issue) and *after*, the defaults
(the footprint's rim and the rim carried ahead). Each model is verified with
:func:`casl.verify` at the default grid for ``casl.SafetyFilter(model)``, and its training data's
margins are read (:func:`casl.margins`).

*verify s* is the wall-clock time (``Verification.seconds``) with ``VerifyConfig()``'s threads
(one per core), *cpu s* this process's CPU time (less sensitive to other work on a shared
machine), and *1 thread s* the wall-clock time of the same verification on one thread, run
right after it in the same process (the baseline of the threads' speed-up; same cells). The
figures of the implementation before issue 12's speed-up (per-cell distance matrices, 20-59 s)
are quoted in ``docs/verify.md``.

Targets (issue 12): <= 2 s per bundled world at the default cell size; certified share of
``{h >= level}`` >= 95 % on paper and doorway (cluttered reported); false-safe area reported for
all worlds before and after, 0 wherever runs show the obstacle (the column *near contacts*: the
false-safe area within 0.5 m of a failed run's recorded contact).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import casl
from casl.assessment.verification import Verification, VerifyConfig

NEAR = 0.5  # [m] "where runs show the obstacle": within this of a failed run's contact


def near_contacts(v: Verification, model: casl.SafetyModel) -> float:
    """False-safe area [m^2] within ``NEAR`` of some failed run's recorded contact."""
    contacts = [f["contact"] for f in model.info.get("evidence", {}).get("failures", [])]
    if not contacts or not v.floor_mask.any():
        return 0.0
    i, j = np.nonzero(v.floor_mask)
    centres = np.column_stack([i, j]) * v.step + np.array(v.origin) + v.step / 2
    d = np.linalg.norm(centres[:, None] - np.array(contacts)[None], axis=2).min(axis=1)
    return float(np.sum(d <= NEAR) * v.step**2)


def one(
    world: casl.World, dataset: casl.Dataset, barrier: str, cfg: VerifyConfig
) -> dict[str, Any]:
    t = time.perf_counter()
    model = casl.fit(
        dataset, casl.fit_config_for(dataset, world, {"barrier": barrier}).config
    ).model
    fit_s = time.perf_counter() - t
    cpu = time.process_time()
    v = casl.verify(model, world, cfg, dataset=dataset)
    cpu = time.process_time() - cpu
    alone = casl.verify(model, world, cfg.model_copy(update={"threads": 1}), dataset=dataset)
    assert np.array_equal(alone.status, v.status), "threads changed the cells"
    s = v.summary()
    return {
        "world": world.name,
        "barrier": barrier,
        "fit_s": fit_s,
        "verify_s": v.seconds,
        "verify_cpu_s": cpu,
        "verify_1_thread_s": alone.seconds,
        "threads": cfg.workers,
        "certified_share": s["certified_share"],
        "violated_share": s["violated_share"],
        "unknown_share": s["unknown_share"],
        "cells": s["cells"],
        "false_safe_area_m2": s["false_safe_area_m2"],
        "false_safe_near_contacts_m2": near_contacts(v, model),
        "false_safe_regions": s["false_safe_regions"][:5],
        "margins": s["margins"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--worlds",
        nargs="+",
        default=["paper", "doorway", "cluttered", "tests/data/worlds/hallway.json"],
    )
    parser.add_argument("--runs", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cell", type=float, default=VerifyConfig().cell)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    cfg = VerifyConfig(cell=args.cell)
    rows = []
    print(f"verify on {cfg.workers} threads (VerifyConfig().threads: one per core, at most 4)")
    print(
        f"{'world':10} {'barrier':10} {'verify s':>8} {'cpu s':>6} {'1 thread s':>10} "
        f"{'certified':>9} {'violated':>8} "
        f"{'unknown':>8} {'false-safe m2':>13} {'near contacts':>13}  "
        "worst margins (safe / condition / contact)"
    )
    for name in args.worlds:
        world = casl.World.load(name)
        dataset = casl.scripted_dataset(world, n_runs=args.runs, seed=args.seed)
        for barrier in ("lookahead", "footprint"):
            r = one(world, dataset, barrier, cfg)
            rows.append(r)
            m = r["margins"]
            worst = " / ".join(
                "-" if m[k]["worst"] is None else f"{m[k]['worst']['margin']:+.3f}"
                for k in ("safe", "condition", "contact")
            )
            print(
                f"{r['world']:10} {barrier:10} {r['verify_s']:8.1f} {r['verify_cpu_s']:6.1f} "
                f"{r['verify_1_thread_s']:10.1f} "
                f"{100 * r['certified_share']:8.1f}% {100 * r['violated_share']:7.1f}% "
                f"{100 * r['unknown_share']:7.1f}% {r['false_safe_area_m2']:13.3f} "
                f"{r['false_safe_near_contacts_m2']:13.3f}  {worst}",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
