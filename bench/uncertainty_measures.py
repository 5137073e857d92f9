"""Which uncertainty measure predicts where the next run changes ``h``?

For each world, seed and number of runs ``n``: fit the first ``n`` scripted runs
(:func:`casl.scripted_runs`, styles in turn), compute every measure of :mod:`casl.uncertainty` on
a grid of free floor (0.2 m), fit again with run ``n + 1`` added, and rank-correlate (Spearman)
each measure with ``|h_{n+1} - h_n|``: over all free floor (where will the map change, not knowing
the next run), and over the floor within 1 m of where the next run went (given where it goes, how
much does it change there: what choosing a run's start and target can use). Also the share of the
10 % most uncertain points that fall in the 10 % of largest change (0.10 = chance).

    PYTHONPATH=. python3 bench/uncertainty_measures.py [--seeds 3] [--runs 4 8 12]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import spearmanr

import casl
from casl.active.uncertainty import MEASURES, uncertainty_of
from casl.data.world import World


def grid(world: World, step: float = 0.2) -> np.ndarray:
    xmin, xmax, ymin, ymax = world.bounds
    gx, gy = np.meshgrid(
        np.arange(xmin + step / 2, xmax, step), np.arange(ymin + step / 2, ymax, step)
    )
    g = np.column_stack([gx.ravel(), gy.ravel()])
    return g[world.clearance(g) > 0]


def top_overlap(u: np.ndarray, change: np.ndarray, share: float = 0.1) -> float:
    k = max(1, int(share * len(u)))
    top_u = set(np.argsort(-u, kind="stable")[:k].tolist())
    top_c = set(np.argsort(-change, kind="stable")[:k].tolist())
    return len(top_u & top_c) / k


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", nargs="+", default=["paper", "doorway"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--runs", type=int, nargs="+", default=[4, 7, 10, 13])
    ap.add_argument("--bootstrap", type=int, default=4)
    ap.add_argument("--json", help="write the per-case figures here")
    args = ap.parse_args()
    cases = []
    for name in args.worlds:
        world = World.load(name)
        g = grid(world)
        for seed in range(args.seeds):
            runs = casl.scripted_runs(world, n_runs=max(args.runs) + 1, seed=seed)
            base = casl.scripted_dataset(world, n_runs=0, seed=seed)
            for n in args.runs:
                before = base.with_demonstrations(runs[:n])
                after = base.with_demonstrations(runs[: n + 1])
                cfg = casl.fit_config_for(before, world).config
                r0, r1 = casl.fit(before, cfg), casl.fit(after, cfg)
                change = np.abs(r1.model.h(g) - r0.model.h(g))
                new = r1.model.barrier_points(runs[n].states).reshape(-1, 2)
                near = cKDTree(new).query(g)[0] <= 1.0
                row = {"world": name, "seed": seed, "n": n, "next": runs[n].id}
                for m in MEASURES:
                    t0 = time.perf_counter()
                    u = uncertainty_of(r0, before, measure=m, samples=args.bootstrap, seed=seed)
                    values = u.points(g)
                    row[f"{m}_s"] = time.perf_counter() - t0
                    row[f"{m}_all"] = float(spearmanr(values, change).statistic)
                    row[f"{m}_near"] = float(spearmanr(values[near], change[near]).statistic)
                    row[f"{m}_top"] = top_overlap(values, change)
                cases.append(row)
                print(
                    f"{name} seed {seed} n {n:2d} next {runs[n].id:14s} "
                    + " ".join(
                        f"{m}: {row[f'{m}_all']:+.2f}/{row[f'{m}_near']:+.2f}" for m in MEASURES
                    ),
                    flush=True,
                )
    print("\nmedian over cases (Spearman all floor / near the next run; top-10% overlap; time)")
    for m in MEASURES:
        col = {k: np.median([c[f"{m}_{k}"] for c in cases]) for k in ("all", "near", "top", "s")}
        print(
            f"{m:10s} all {col['all']:+.2f}  near {col['near']:+.2f}  top10 {col['top']:.2f}  "
            f"{col['s']:.2f} s"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(cases, fh, indent=1)


if __name__ == "__main__":
    main()
