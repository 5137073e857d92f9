"""The module paths casl had before its layers (casl/_moved.py) still import, as the same module
objects as the new paths; and every dotted casl name the README and docs/ give resolves."""

from __future__ import annotations

import importlib
import pickle
import re
from pathlib import Path

import pytest

import casl
from casl._moved import MOVED, new_path

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_path_is_the_module_at_its_new_path(old):
    assert importlib.import_module(old) is importlib.import_module(MOVED[old])


def test_a_module_under_a_moved_package_follows_it():
    old = importlib.import_module("casl.verification.floor")
    assert old is importlib.import_module("casl.assessment.verification.floor")
    assert old.__spec__.name == "casl.assessment.verification.floor"  # its own spec kept
    assert new_path("casl.dynamics.unicycle") == "casl.core.dynamics.unicycle"
    assert new_path("casl.filter.qp") is None  # what did not move is not redirected


def test_old_from_imports_and_attributes_work():
    from casl.kernel import rbf_features  # noqa: F401  (a script's import of before)

    from casl import sim

    assert sim.Simulator is casl.Simulator
    assert casl.world.World is casl.World  # a submodule read as an attribute of casl
    assert casl.core.kernel is importlib.import_module("casl.kernel")


def test_a_pickle_names_the_new_path_and_loads_under_either():
    world = casl.World.load("paper")
    data = pickle.dumps(world)
    assert b"casl.data.world" in data and b"casl.world\n" not in data
    assert pickle.loads(data).name == "paper"


DOTTED = re.compile(
    r"`(casl(?:\.[A-Za-z_][A-Za-z0-9_]*)+)(?![\w/])"
)  # not a format (casl.model/v3)
NOT_CODE = {"casl.commands", "casl.db"}  # the entry-point group and the database file


def _documented_names() -> set[str]:
    texts = [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
    found = {m.group(1) for path in texts for m in DOTTED.finditer(path.read_text())}
    return found - NOT_CODE


def _resolve(dotted: str) -> object:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            value: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            value = getattr(value, attribute)
        return value
    raise ModuleNotFoundError(dotted)


def test_every_casl_name_the_docs_give_resolves():
    names = _documented_names()
    assert len(names) > 50 and "casl.SafetyFilter" in names
    missing = []
    for name in sorted(names):
        try:
            _resolve(name)
        except (ImportError, AttributeError):
            missing.append(name)
    assert missing == []
