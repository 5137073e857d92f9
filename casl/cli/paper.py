"""``casl paper --out DIR``: reproduce the paper's preliminary result in one command.

Writes ``dataset.json`` (casl.dataset/v1), ``model.json`` (casl.model/v2), ``metrics.json``
(credit-assignment and safe-set figures against the true obstacle, timings) and ``figure.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from casl.cli.arguments import seed, whole
from casl.cli.options import add_fit_options, fit_overrides
from casl.core.errors import InvalidConfig

MAX_RUNS = 1000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paper", help="reproduce the paper's preliminary result (dataset, model, metrics, figure)"
    )
    p.add_argument("--out", required=True, help="directory to write into (created if missing)")
    p.add_argument("--seed", type=seed, default=0, help="scenario seed (default 0)")
    runs = whole(0, MAX_RUNS, "the paper has 8 and 6; a thousand already take minutes to fit")
    p.add_argument("--successes", type=runs, default=8, help="successful runs (default 8)")
    p.add_argument("--failures", type=runs, default=6, help="failed runs (default 6)")
    add_fit_options(p)
    p.set_defaults(func=run)


def _blamed(quality: dict[str, float]) -> str:
    """The share of contacts blamed, or that there were none (no failed runs, nothing to blame)."""
    if "contacts_blamed" not in quality:
        return "no failed runs, no contacts to blame"
    return f"contacts blamed {quality['contacts_blamed']:.0%}"


def run(args: argparse.Namespace) -> int:
    from casl.assessment.metrics import evaluate_fit
    from casl.core.files import check_folder_writable, write_atomically
    from casl.drawing.figures import plot_fit  # here: `casl paper --help` stays quick
    from casl.learner import fit, fit_config_for
    from casl.simulation.scenarios import PaperScenario, paper_dataset

    config = fit_config_for(None, overrides=fit_overrides(args)).config
    if args.successes + args.failures == 0:
        raise InvalidConfig("--successes and --failures must not both be 0")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InvalidConfig(f"--out {args.out!r} is a file, not a folder")
    check_folder_writable(out)  # before the work: a folder it cannot write fails now
    scenario = PaperScenario()
    dataset = paper_dataset(n_success=args.successes, n_failure=args.failures, seed=args.seed)
    result = fit(dataset, config)
    quality = evaluate_fit(result, dataset, scenario.clearance, bounds=scenario.bounds)
    metrics: dict[str, object] = dict(quality)
    metrics.update(
        status=result.status,
        samples=result.n_samples,
        centers=result.n_centers,
        constraints=result.n_constraints,
        build_s=result.build_time,
        solve_s=result.solve_time,
        sigma=result.model.sigma,
    )
    out.mkdir(parents=True, exist_ok=True)  # only now: a refused or failed run leaves no folder
    dataset.save(out / "dataset.json")
    result.model.save(out / "model.json")
    write_atomically(out / "metrics.json", json.dumps(metrics, indent=2))
    cx, cy = scenario.obstacle_center
    plot_fit(
        result,
        dataset,
        out / "figure.png",
        bounds=scenario.bounds,
        obstacles=[(cx, cy, scenario.obstacle_radius)],
        title="CASL: learned safety value function h(x), paper scenario",
    )
    print(
        f"{result.status} in {(result.build_time + result.solve_time) * 1e3:.0f} ms: "
        f"IoU {quality['iou']:.2f}, obstacle covered {quality['obstacle_covered']:.0%}, "
        f"{_blamed(quality)} -> {out}/"
    )
    return 0
