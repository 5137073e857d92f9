"""The worlds the closed-loop benches drive by default: the three bundled ones and the test
worlds (``tests/data/worlds``: ``hallway`` made as a world nobody tuned on, ``office`` and
``lobby`` made afterwards and never tuned on)."""

from __future__ import annotations

from pathlib import Path

TEST_WORLDS = Path(__file__).resolve().parents[1] / "tests/data/worlds"
DRIVEN_WORLDS = [
    "paper",
    "doorway",
    "cluttered",
    *(str(TEST_WORLDS / f"{name}.json") for name in ("hallway", "office", "lobby")),
]
