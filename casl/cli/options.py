"""Command-line options shared by several sub-commands."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from casl.data.demonstrations import Dataset
    from casl.learner import FitResult


def add_fit_options(parser: argparse.ArgumentParser) -> None:
    """``--sigma --C --gamma-dyn --alpha ...``: the :class:`casl.FitConfig` fields."""
    group = parser.add_argument_group("fit options (defaults from the paper)")
    group.add_argument("--sigma", type=float, help="RBF width (default: from the data's extent)")
    group.add_argument("--C", dest="C", type=float, help="slack penalty (default 1)")
    group.add_argument(
        "--gamma-dyn", dest="gamma_dyn", type=float, help="barrier margin (default 0.1)"
    )
    group.add_argument("--alpha", type=float, help="class-K gain (default 1)")
    group.add_argument(
        "--center-spacing", dest="center_spacing", type=float, help="lattice step / sigma"
    )
    group.add_argument("--merge", type=float, help="merge cell / sigma; 0 keeps every sample")
    group.add_argument("--norm", choices=["rkhs", "l2"])
    group.add_argument(
        "--dynamics-on", dest="dynamics_on", choices=["semisafe", "successful", "none"]
    )
    group.add_argument("--failure-time-weight", dest="failure_time_weight", type=float)
    group.add_argument("--unexplored", choices=["optimistic", "pessimistic", "fitted"])
    group.add_argument(
        "--barrier",
        choices=["footprint", "lookahead"],
        help="unicycle: keep h >= 0 on the footprint's rim (default) or one look-ahead point",
    )
    group.add_argument("--footprint-points", dest="footprint_points", type=int)
    group.add_argument(
        "--space",
        choices=["floor", "margins"],
        help="unicycle: h on the floor (the paper's program) or over the clearance at the "
        "chair's rim, a margin that carries to any world",
    )
    group.add_argument(
        "--margin-residual",
        dest="margin_residual",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="margins: also a positional residual on each driven world's floor, for failures "
        "with nothing near (off by default: docs/margins.md)",
    )


def fit_warnings(result: FitResult, dataset: Dataset) -> list[str]:
    """Lines to print on stderr about a fit that succeeded but cannot be what was meant: a width
    wider than all the runs, with which ``h`` hardly varies over the floor they drove."""
    import numpy as np

    from casl.core.model import SafetyModel

    if not isinstance(result.model, SafetyModel):  # a margins model has no floor width
        return []
    dyn = dataset.dynamics_model()  # where h is read: its barrier point, in d coordinates
    xy = np.concatenate([dyn.barrier_map(d.states) for d in dataset.demonstrations])
    extent = float(np.max(np.ptp(xy, axis=0)))
    sigma = result.model.sigma
    if sigma <= extent:
        return []
    blamed = f"{int(result.credit.blamed.sum())}/{result.credit.h.size} failure samples blamed"
    return [
        f"warning: sigma {sigma:g} is wider than the runs' extent {extent:.3g}: h hardly varies "
        f"over the floor they drove, so this fit cannot tell safe places from unsafe ones "
        f"({blamed}); give a sigma below {extent:.3g}"
    ]


def fit_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`FitConfig` fields the options set (for :func:`casl.learner.fit_config_for`,
    which validates them and names a bad one)."""
    from casl.learner import FitConfig

    return {
        name: getattr(args, name)
        for name in FitConfig.model_fields
        if getattr(args, name, None) is not None
    }
