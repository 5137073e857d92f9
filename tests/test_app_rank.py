"""The words of the Rank and Suggest folders: a status line that keeps its length while a fit
runs, and suggestion reasons in plain words (no h, sigma, score or coordinates)."""

from __future__ import annotations

import re

import pytest

from app.panels.rank import RankPanel
from app.panels.suggest import WHY, plain_reason
from app.profiles import WorldView
from casl.active.suggest import suggest
from casl.data.world import World
from casl.simulation.drivers import scripted_dataset


def test_fitting_takes_the_place_of_the_latency_so_the_status_keeps_its_length():
    idle = WorldView(status="fit 3 in 0.84 s: 436 samples, 453 centres", last_latency=1.27)
    busy = WorldView(status=idle.status, last_latency=1.27, fitting=True)
    shown, fitting = RankPanel.status_line(idle), RankPanel.status_line(busy)
    assert "shown 1.27 s after the change" in shown and "fitting…" not in shown
    assert "fitting…" in fitting and "after the change" not in fitting
    assert len(fitting) <= len(shown)


@pytest.mark.parametrize("name", ["paper", "cluttered"])
def test_drive_reasons_read_in_plain_words(name):
    world = World.load(name)
    data = scripted_dataset(world, n_runs=4, seed=0)
    found = suggest(data, world, k=3, kinds=["drive"]) + suggest(
        data.with_demonstrations([]), world, k=1, kinds=["drive"]
    )
    for s in found:
        text = plain_reason(s)
        assert any(text.startswith(say) for _, say in WHY), s.reason  # every reason is known
        assert not re.search(r"σ|sigma|score|h = |\(\d+\.\d, \d+\.\d\)", text)
        assert "ghost chair" in text and "rate how it felt" in text
