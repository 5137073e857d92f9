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
        if (
            isinstance(node, ast.Attribute)
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            owner = ast.unparse(node.value)
            assert owner == "self", f"{path.name} reaches into {owner}.{node.attr}"


WIRING_IMPORTS = {"casl.core.errors", "casl.filter", "casl.storage", "casl.data.world"}


def test_the_session_is_wiring_only():
    """The session imports no maths (no numpy, no learner, no kernel: only the library's errors,
    filter, storage and worlds) and computes nothing: no arithmetic but counters and the
    tick's stagger."""
    tree = ast.parse((APP / "session.py").read_text())
    imported = {
        node.module if isinstance(node, ast.ImportFrom) else alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in node.names
    }
    library = {m for m in imported if m and m.split(".")[0] in ("casl", "numpy", "math", "scipy")}
    assert library <= WIRING_IMPORTS, sorted(library - WIRING_IMPORTS)
    arithmetic = sorted(
        ast.unparse(node)
        for node in ast.walk(tree)
        if isinstance(node, ast.BinOp | ast.AugAssign)
        and not isinstance(node.op, ast.BitOr)  # ``X | None`` annotations
        and not ast.unparse(node).endswith("+= 1")  # counters
    )
    assert arithmetic == ["k % TRAIL_EVERY", "k += self.id"]


def test_the_safety_filter_and_the_fit_config_are_built_in_one_place_each():
    sources = {p.name: p.read_text() for p in APP.rglob("*.py")}
    assert sum(s.count("SafetyFilter(") for s in sources.values()) == 1
    assert sum(s.count("fit_config_for(") for s in sources.values()) == 1  # the library's one rule
    assert sum(s.count("FitConfig(") for s in sources.values()) == 0


def test_the_apps_assist_is_safety_filter_of_the_model():
    """The app builds ``SafetyFilter(model, <the chair's dynamics>)`` with nothing of its own,
    which is exactly ``SafetyFilter(model)``: the assist ``casl evaluate`` reports."""
    import re

    import casl
    from casl.simulation.sim import WheelchairConfig

    calls = [
        m
        for p in APP.rglob("*.py")
        for m in re.findall(r"SafetyFilter\(([^)]*\))?\)", p.read_text())
    ]
    assert calls == ["product.model, self.config.dynamics()"]
    dataset = casl.scripted_dataset(casl.World.load("paper"), n_runs=4, seed=0)
    model = casl.fit(dataset).model
    app_filter = casl.SafetyFilter(model, WheelchairConfig().dynamics())
    library = casl.SafetyFilter(model)
    assert (app_filter.alpha, app_filter.level) == (library.alpha, library.level)
    assert app_filter.weights.tolist() == library.weights.tolist()
    assert (
        app_filter.u_min.tolist() == library.u_min.tolist()
        and app_filter.u_max.tolist() == library.u_max.tolist()
    )
    x, u = [2.0, 1.5, 0.7], [1.2, 0.4]
    assert app_filter.filter(x, u).u.tolist() == library.filter(x, u).u.tolist()
