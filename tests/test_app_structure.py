"""The app's shape: panels see the tab through its interface only, and the session is wiring."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[1] / "app"
PANELS = sorted((APP / "panels").glob("*.py"))


@pytest.mark.parametrize("path", PANELS, ids=lambda p: p.name)
def test_a_panel_neither_imports_the_session_nor_touches_private_state(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.module != "app.session", f"{path.name} imports app.session"
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            owner = ast.unparse(node.value)
            assert owner == "self", f"{path.name} reaches into {owner}.{node.attr}"


def test_the_session_is_wiring_only():
    assert len((APP / "session.py").read_text().splitlines()) < 300


def test_the_safety_filter_and_the_fit_config_are_built_in_one_place_each():
    sources = {p.name: p.read_text() for p in APP.rglob("*.py")}
    assert sum(s.count("SafetyFilter(") for s in sources.values()) == 1
    assert sum(s.count("FitConfig(") for s in sources.values()) == 1
