"""What :func:`casl.verify` refuses, and why: a model not of the wheelchair or not learned in
the world, and a grid too large for the memory it may use."""

from __future__ import annotations

import math

import numpy as np

from casl.assessment.verification.config import VerifyConfig
from casl.core.dynamics import Unicycle
from casl.core.errors import InvalidConfig, WorldMismatch
from casl.core.model import SafetyModel
from casl.data.world import World

BYTES_PER_CELL = 2000  # >= the peak working memory per top-level cell (measured 500-900 bytes)


EVIDENCE_TOLERANCE = (
    0.1  # [m] a contact this far (plus the look-ahead) from every surface: another world
)


def check_learned_in(model: SafetyModel, world: World) -> Unicycle:
    """The model must be the wheelchair's and have been learned in this world (``casl verify``
    and ``casl evaluate`` refuse another world in the same words)."""
    named = model.info.get("world")
    if isinstance(named, str) and named != world.name:
        raise WorldMismatch(
            f"the model was learned in world {named!r}, not {world.name!r}; pass --world {named}"
        )
    dyn = model.dynamics_model()
    if isinstance(model, SafetyModel):
        model.require_planar("verification")
    if not isinstance(dyn, Unicycle):
        raise InvalidConfig(
            f"the worlds are driven by the wheelchair (unicycle dynamics); this model was learned "
            f"for {model.dynamics!r}"
        )
    xmin, xmax, ymin, ymax = world.bounds
    c = model.centers
    if not (
        c[:, 0].max() >= xmin
        and c[:, 0].min() <= xmax
        and c[:, 1].max() >= ymin
        and c[:, 1].min() <= ymax
    ):
        raise InvalidConfig(
            f"the model's h lives on x {c[:, 0].min():.2f}..{c[:, 0].max():.2f}, y "
            f"{c[:, 1].min():.2f}..{c[:, 1].max():.2f}, off world {world.name!r}'s floor "
            f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}]"
        )
    for failure in (model.info.get("evidence") or {}).get("failures", []):
        contact = np.asarray(failure.get("contact", []), float).reshape(-1)
        if contact.shape != (2,):
            continue
        gap = float(world.clearance(contact[None])[0])
        if abs(gap) > EVIDENCE_TOLERANCE + float(np.max(model.points.anchors[:, 0])):
            raise InvalidConfig(
                f"the model's failed run {failure.get('id')!r} touched something at "
                f"({contact[0]:.2f}, {contact[1]:.2f}), {gap:.2f} m from every surface of world "
                f"{world.name!r}: it was learned in another world"
            )
    return dyn


_check = check_learned_in


def check_cell(world: World, cfg: VerifyConfig) -> None:
    """A top cell at most half the floor's smaller side: a larger one covers the room in one or
    two cells, so it can neither certify nor locate anything (``--cell 100`` reported a
    false-safe area of 625 m^2 in an 8 m room)."""
    xmin, xmax, ymin, ymax = world.bounds
    most = min(xmax - xmin, ymax - ymin) / 2
    if cfg.cell > most:
        raise InvalidConfig(
            f"--cell {cfg.cell:g} m exceeds half the smaller side of world {world.name!r}'s floor "
            f"({most:g} m): such a cell cannot say where anything is; give a cell of at most "
            f"{most:g} m"
        )


def _memory(world: World, cfg: VerifyConfig, reach: float) -> tuple[int, float]:
    xmin, xmax, ymin, ymax = world.bounds
    top = math.ceil((xmax - xmin) / cfg.cell) * math.ceil((ymax - ymin) / cfg.cell)
    f = cfg.floor
    floor = ((xmax - xmin + 2 * reach) / f + 2) * ((ymax - ymin + 2 * reach) / f + 2)
    return top * cfg.headings, (top * cfg.headings * BYTES_PER_CELL + floor * 400) / 1e6
