"""The options of a fit (:class:`FitConfig`), and the one rule that chooses them for a dataset.

Every default is the paper's where the paper gives one (``C = 1``, ``gamma_dyn = 0.1``,
``alpha = 1``). Lengths are in units of ``sigma``, so the same defaults serve the unit-square
paper scenario and rooms measured in metres.

:func:`fit_config_for` is the single source of the settings that ``casl fit``, ``casl fit
--profile`` and the app use, in this order: options given explicitly; the ``fit`` block of the
world the dataset was driven in (a bundled world, named by the dataset's ``world`` field or
passed); the defaults of the dataset's dynamics (:data:`DYNAMICS_DEFAULTS`); :class:`FitConfig`'s
own. Wheelchair runs that name several worlds are fitted as the person's margins
(``space="margins"``, ``docs/margins.md``), with :data:`MARGINS_DEFAULTS`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from casl.core.errors import InvalidConfig, InvalidWorld, WorldMismatch, first_error

if TYPE_CHECKING:
    from casl.data.demonstrations import Dataset
    from casl.data.world import World


class FitConfig(BaseModel):
    """Options of :func:`casl.fit`, with the paper's defaults (``C = 1``, ``gamma_dyn = 0.1``,
    ``alpha = 1``); each open choice of the paper is one field, its reason in
    :mod:`casl.learner.program`."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    # The upper bounds are what the solver can resolve: h is of the rewards' size (about 1), so
    # a slack penalty beyond 1e6 x the norm's weight (x contact_penalty at a contact) leaves the
    # norm below Clarabel's tolerances (C = 1e8 is reported infeasible), and a margin or gain
    # beyond 1e3 asks h to climb more than a thousand times its own size per second.
    C: float = Field(default=1.0, gt=0, le=1e6, description="penalty on the failure slack")
    gamma_dyn: float = Field(
        default=0.1, ge=0, le=1e3, description="margin of the barrier condition"
    )
    alpha: float = Field(
        default=1.0, gt=0, le=1e3, description="class-K gain of the barrier condition [1/s]"
    )
    sigma: float | None = Field(default=None, gt=0, description="RBF width; None: from the data")
    sigma_fraction: float = Field(
        default=1.0 / 12.0,
        gt=0,
        le=1,
        description="if sigma is None: this x the data's larger extent",
    )
    center_spacing: float = Field(default=1.0, ge=0.25, le=4, description="lattice step / sigma")
    center_margin: float = Field(
        default=2.0, ge=0, le=10, description="lattice beyond the data / sigma"
    )
    center_reach: float = Field(
        default=2.5, gt=0, le=10, description="keep centres this near data / sigma"
    )
    merge: float = Field(
        default=0.25, ge=0, le=2, description="merge cell side / sigma; 0: a row per sample"
    )

    @field_validator("merge")
    @classmethod
    def _merge_is_zero_or_a_cell(cls, value: float) -> float:
        """A cell below 1e-3 sigma merges nothing that 0 would not keep apart, and its cell keys
        (position / cell) overflow the 64-bit integers they are counted in."""
        if 0 < value < 1e-3:
            raise ValueError("should be 0 (a row per sample) or at least 0.001")
        return value

    norm: Literal["rkhs", "l2"] = Field(default="rkhs", description="theta' K theta, or |theta|^2")
    dynamics_on: Literal["semisafe", "successful", "none"] = Field(
        default="semisafe", description="which samples get the barrier-condition constraint"
    )
    failure_time_weight: float = Field(
        default=6.0, ge=0, le=20, description="p: slack weight (p + 1) (t / T)^p along a failed run"
    )
    unexplored: Literal["optimistic", "pessimistic", "fitted"] = "optimistic"
    unexplored_margin: float = Field(
        default=0.1, gt=0, description="|h| far from all data, if not fitted"
    )
    frontier: float = Field(
        default=0.0,
        ge=0,
        le=5,
        description="pessimistic: floor this far (/ sigma) beyond where successful runs went is "
        "asked softly for h <= -unexplored_margin; 0: the bias alone",
    )
    frontier_width: float = Field(
        default=1.0,
        gt=0,
        le=1,
        description="width / sigma of a narrow centre at each frontier point, so h can fall "
        "from a close pass to the frontier within a fraction of a width; 1: none",
    )
    barrier: Literal["footprint", "lookahead"] = Field(
        default="footprint",
        description="unicycle: keep h >= 0 on the rim of the round footprint, or on the one "
        "look-ahead point (casl.model/v1)",
    )
    footprint_points: int = Field(
        default=8, ge=3, le=32, description="points on the footprint's rim (barrier=footprint)"
    )
    contact_penalty: float = Field(
        default=100.0,
        ge=1,
        le=1e4,
        description="x C on the slack of a contact (h <= r_f where the chair touched something): "
        "an exact penalty, so the bound holds whenever the data allow it",
    )
    fine_width: float = Field(
        default=1.0 / 3.0,
        gt=0,
        le=1,
        description="width / sigma of the narrow centres around contacts; 1: none",
    )
    fine_reach: float = Field(
        default=2.5, gt=0, le=10, description="narrow centres this near a contact / their width"
    )
    max_centers: int = Field(default=5000, ge=1, description="refuse to build a larger program")
    solver_reuse: int = Field(
        default=0,
        ge=0,
        le=16,
        description="Clarabel solvers kept by the sparsity pattern of their program: a refit of "
        "the same rows and centres with new values (a re-rating) skips the solver's setup, a "
        "fifth to a third of a solve, for the same h to 2e-8 (casl.learner.solver); each holds "
        "15-35 MB. 0 (a new solver every time): a fit then depends on its input alone, bit for "
        "bit; a long-lived process that refits the same profiles sets SERVICE_DEFAULTS",
    )
    space: Literal["floor", "margins"] = Field(
        default="floor",
        description="floor: h on floor positions, the paper's program; margins: h over the "
        "clearance at the chair's rim, a margin that carries to any world (casl.core.margin_model)",
    )
    margin_width: float = Field(
        default=0.05, gt=0, le=1, description="margins: RBF width in clearance [m]"
    )
    margin_low: float = Field(
        default=-0.1, lt=0, ge=-1, description="margins: clearance [m] below which h is constant"
    )
    margin_cap: float | None = Field(
        default=None,
        gt=0,
        le=10,
        description="margins: clearance [m] beyond which more room changes nothing; None: the "
        "most any successful run kept, at most 3 m",
    )
    margin_monotone: bool = Field(
        default=True, description="margins: more room is never less safe (h_m' >= 0)"
    )
    margin_start_zone: float = Field(
        default=0.5,
        ge=0,
        le=5,
        description="margins: a successful run vouches for the clearance it kept from this far "
        "[m] from its start on (where the chair was put is no clearance the person chose)",
    )
    margin_too_close: bool = Field(
        default=True,
        description="margins: a semisafe run (rated too close) felt too close at its closest "
        "approach: h there at most its reward, softly (at C), so ratings set the margin",
    )
    margin_residual: bool = Field(
        default=False,
        description="margins: also a positional residual h_p on the floor of each world the "
        "runs were driven in, for what belongs to a place (a spot that felt unsafe with nothing "
        "near); it carries to no other world (docs/margins.md)",
    )
    floor_width: float = Field(
        default=0.1,
        ge=0.05,
        le=1,
        description="margins: lattice width [m] of h drawn on a world's floor (for the assist): "
        "0.1 keeps its level sets within 2 cm of the margin's, 0.15 within 5 cm",
    )


DYNAMICS_DEFAULTS: dict[str, dict[str, Any]] = {
    # A wheelchair in a room [m]: a width of the footprint's size; only driven floor is safe, so
    # that obstacles nobody has touched yet are kept out of too, from half a width beyond where
    # any chair's rim went (without it the assist let the chair clip a wall end that every run
    # had passed 0.15 m away: docs/worlds.md); merge cells of half a width, since the
    # footprint's rim gives eight points a sample.
    "unicycle": {"sigma": 0.3, "unexplored": "pessimistic", "merge": 0.5, "frontier": 0.5},
}


# A process that refits the same people's runs again and again (the app's solver process,
# fit_config_for(service=True)): keep the solvers of the last two programs, so that a re-rating
# skips the solver's setup (casl.learner.solver; 2 x 15-35 MB). Elsewhere a fit is the same
# bit for bit whatever was fitted before it.
SERVICE_DEFAULTS: dict[str, Any] = {"solver_reuse": 2}

# A fit over the clearance (space="margins", casl.learner.margins): the barrier condition would
# assert on every run rated too close that its approach was admissible, which the rating denies.
MARGINS_DEFAULTS: dict[str, Any] = {"dynamics_on": "none"}

UPPER_BOUND_REASONS: dict[str, str] = {
    "C": "beyond, the slack's weight drowns the norm below the solver's tolerances",
    "gamma_dyn": "h is of the rewards' size, about 1; no h climbs a thousand times that a second",
    "alpha": "a gain beyond 1e3 /s asks h to recover within a millisecond, below any sample step",
}


@dataclass(frozen=True)
class ChosenConfig:
    """The settings :func:`fit_config_for` chose, and where each came from."""

    config: FitConfig
    sources: dict[str, str]  # field -> "option", "world NAME", "unicycle default"

    def describe(self) -> str:
        """One line: the settings that differ from :class:`FitConfig`'s defaults, and why."""
        if not self.sources:
            return "FitConfig defaults"
        parts = [f"{k}={getattr(self.config, k)!s} ({v})" for k, v in self.sources.items()]
        return ", ".join(parts) + "; other fields: FitConfig defaults"


def fit_config_for(
    dataset: Dataset | None = None,
    world: World | str | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    service: bool = False,
) -> ChosenConfig:
    """The fit settings for ``dataset`` (module docstring): ``overrides`` > the world's ``fit`` >
    the dynamics' defaults > :class:`FitConfig`. The runs of one person in several worlds (the
    wheelchair's) are fitted as their margins (``space="margins"``, :mod:`casl.learner.margins`):
    a floor's coordinates say nothing of another floor's. ``world`` defaults to the bundled world
    the dataset names, if any; a name that is no bundled world is refused there as when passed,
    and so is a world other than the one the dataset names (:class:`casl.WorldMismatch`).
    ``service``: for a long-lived process's refits (the app's), with :data:`SERVICE_DEFAULTS`
    under the dynamics' defaults."""
    from casl.data.world import World, list_worlds  # loaded when a world is named, not at import

    sources: dict[str, str] = {}
    values: dict[str, Any] = {}
    dynamics = dataset.dynamics if dataset is not None else None
    for key, value in DYNAMICS_DEFAULTS.get(dynamics or "", {}).items():
        values[key], sources[key] = value, f"{dynamics} default"
    if service:  # the app's refits (SERVICE_DEFAULTS)
        for key, value in SERVICE_DEFAULTS.items():
            values[key], sources[key] = value, "service default"
    named = (dataset.model_extra or {}).get("world") if dataset is not None else None
    named = named if isinstance(named, str) else None
    several = len(run_worlds(dataset)) > 1 if dataset is not None else False
    if several and dynamics == "unicycle":  # one person's runs in several rooms: their margins
        values["space"], sources["space"] = "margins", "runs in several worlds"
    margins = (overrides or {}).get("space", values.get("space")) == "margins"
    if world is None and named is not None:
        if named not in list_worlds():  # refused as a --world of that name is
            raise InvalidConfig(
                f"world {named!r} (the dataset's): no world called {named!r}; bundled worlds: "
                f"{', '.join(list_worlds())}; give its world file (--world FILE)"
            )
        world = named
    if isinstance(world, str):
        try:
            world = World.load(world)
        except InvalidWorld as exc:
            raise InvalidConfig(f"world {world!r}: {exc}") from None
    if world is not None and named is not None and named != world.name and not margins:
        raise WorldMismatch(
            f"the dataset's runs were driven in world {named!r}, not {world.name!r}; "
            f"pass --world {named}"
        )
    if world is not None:
        for key, value in world.fit.items():
            values[key], sources[key] = value, f"world {world.name}"
    for key, value in (overrides or {}).items():
        if value is not None:
            values[key], sources[key] = value, "option"
    if values.get("space") == "margins":
        for key, value in MARGINS_DEFAULTS.items():
            if sources.get(key) not in ("option",) and not str(sources.get(key, "")).startswith(
                "world"
            ):
                values[key], sources[key] = value, "margins default"
    try:
        config = FitConfig(**values)
    except ValidationError as exc:
        err = first_error(exc)
        name = str(err.loc[0]) if err.loc else "config"
        where = {"option": f"--{name.replace('_', '-')}"}.get(
            sources.get(name, ""), f"{name} ({sources.get(name, 'option')})"
        )
        why = UPPER_BOUND_REASONS.get(name) if err.kind.startswith("less_than") else None
        hint = " (a world's fit keys are casl.FitConfig fields)" if "world" in where else ""
        raise InvalidConfig(
            f"{where}: {err.message}{hint}" + (f" ({why})" if why else "")
        ) from None
    return ChosenConfig(config, sources)


def run_worlds(dataset: Dataset) -> set[str]:
    """The worlds the dataset's runs name (each run's ``world``, else the dataset's)."""
    default = (dataset.model_extra or {}).get("world")
    found = set()
    for d in dataset.demonstrations:
        name = (d.model_extra or {}).get("world") or default
        if isinstance(name, str):
            found.add(name)
    return found


__all__ = [
    "DYNAMICS_DEFAULTS",
    "MARGINS_DEFAULTS",
    "SERVICE_DEFAULTS",
    "ChosenConfig",
    "FitConfig",
    "fit_config_for",
    "run_worlds",
]
