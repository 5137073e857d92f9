"""Command-line options shared by several sub-commands."""

from __future__ import annotations

import argparse

from pydantic import ValidationError

from casl.errors import InvalidConfig, first_error
from casl.learner import FitConfig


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


def fit_config_from(args: argparse.Namespace) -> FitConfig:
    """The :class:`FitConfig` the options ask for; a bad value raises :class:`InvalidConfig`."""
    fields = [name for name in FitConfig.model_fields if getattr(args, name, None) is not None]
    values = {name: getattr(args, name) for name in fields}
    try:
        return FitConfig(**values)
    except ValueError as exc:
        if isinstance(exc, ValidationError):
            err = first_error(exc)
            if err.loc:
                name = "--" + str(err.loc[0]).replace("_", "-")
                raise InvalidConfig(f"{name}: {err.message}") from None
        raise InvalidConfig(str(exc)) from None
