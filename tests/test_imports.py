"""The import graph of casl/ and app/, built from the source's ``import`` lines: no circle.

Every ``import`` and ``from ... import`` counts, at module level or inside a function (a circle
hidden in a function is still a circle); only the imports under ``if TYPE_CHECKING:`` do not
(they never run). ``from package import name`` is an edge to ``package.name`` where that is a
module (a compiled one included), else to the package."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import casl

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("casl", "app")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imported(tree: ast.AST, module: str, is_package: bool, modules: set[str]) -> set[str]:
    """The names imported by ``tree`` (``module``'s) as modules where they are among ``modules``
    (``from X import y``: ``X.y`` if that is a module, else ``X``); TYPE_CHECKING blocks left
    out."""
    names: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for other in child.orelse:
                    visit_one(other)
                continue
            visit_one(child)

    def visit_one(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the package this module is in
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                names.add(sub if sub in modules else source)
        visit(node)

    visit(tree)
    return names


def import_graph(appended: dict[str, str] | None = None) -> dict[str, set[str]]:
    """Each module of casl/ and app/ -> the modules of casl/ and app/ it imports (``appended``:
    source text added to some modules, for the test that this one can fail). A compiled module
    (a ``.pyi`` stub beside it) imports nothing of ours."""
    sources = {module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    compiled = {module_name(p) for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.pyi")}
    graph: dict[str, set[str]] = {}
    for module, path in sources.items():
        text = path.read_text() + (appended or {}).get(module, "")
        names = imported(
            ast.parse(text), module, path.name == "__init__.py", set(sources) | compiled
        )
        targets: set[str] = set()
        for name in names - compiled:
            while name and name not in sources:
                name = name.rpartition(".")[0]
            if name and name != module:
                targets.add(name)
        graph[module] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), and self-loops."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def test_the_import_graph_of_casl_and_app_has_no_circle():
    graph = import_graph()
    assert len(graph) > 100 and "casl.filter.safety_filter" in graph
    assert cycles(graph) == []


@pytest.mark.parametrize(
    "source",
    [
        "\ndef f():\n    import casl.simulation.sim\n",  # inside a function: a circle all the same
        "\nfrom casl.simulation.sim import Simulator\n",
        "\nfrom casl.simulation import sim\n",
    ],
)
def test_a_circle_is_found_at_module_level_or_inside_a_function(source):
    """The test above can fail: casl.core.errors importing casl.simulation.sim (which imports it) is
    a circle wherever the import line stands; under ``if TYPE_CHECKING:`` it is none."""
    assert any(
        {"casl.core.errors", "casl.simulation.sim"} <= set(c)
        for c in cycles(import_graph({"casl.core.errors": source}))
    )
    guarded = "\nif TYPE_CHECKING:\n    import casl.simulation.sim\n"
    assert cycles(import_graph({"casl.core.errors": guarded})) == []


def _modules_after(code: str) -> set[str]:
    """The modules loaded in a fresh interpreter after running ``code``."""
    done = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys\nprint(' '.join(sys.modules))"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return set(done.stdout.split())


def test_import_casl_loads_none_of_its_modules():
    """``import casl`` is the package alone (each public name loads its module on first use)."""
    loaded = _modules_after("import casl")
    assert {m for m in loaded if m.startswith("casl.")} == {"casl._moved"}  # old paths
    assert "numpy" not in loaded and "cvxpy" not in loaded


def test_a_script_that_filters_never_imports_the_modelling_layer(tmp_path):
    model = tmp_path / "m.json"
    casl.SafetyModel(
        sigma=0.5, centers=[[0.0, 0.0]], theta=[-1.0], bias=0.5, dynamics="unicycle"
    ).save(model)
    loaded = _modules_after(
        "import casl\n"
        f"f = casl.SafetyFilter(casl.load_model({str(model)!r}))\n"
        "f.filter([1.0, 0.0, 3.1], [0.5, 0.0])"
    )
    assert "casl.filter.safety_filter" in loaded
    assert "cvxpy" not in loaded and "casl.learner" not in loaded


@pytest.mark.parametrize("name", casl.__all__)
def test_every_public_name_is_there_on_first_use(name):
    value = getattr(casl, name)
    assert value is not None and name in dir(casl)
    if name != "__version__":
        assert getattr(value, "__name__", name) == name  # the object, not a module of that name


def test_a_name_that_is_not_public_is_an_attribute_error_and_a_submodule_loads():
    with pytest.raises(AttributeError, match="no attribute 'nonesuch'"):
        casl.nonesuch  # noqa: B018
    loaded = _modules_after("import casl\nassert casl.metrics.evaluate_fit")
    assert "casl.assessment.metrics" in loaded


# casl/ by layer, in the order data flows (README "Layout"): each imports only the layers before it
LAYERS = (
    "core",
    "data",
    "simulation",
    "learner",
    "active",
    "filter",
    "assessment",
    "drawing",
    "storage",
    "cli",
)


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "casl" or len(parts) < 2 or parts[1] not in LAYERS:
        return None
    return LAYERS.index(parts[1])


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """The imports of a layer's module from a layer after it."""
    found = []
    for module, targets in sorted(graph.items()):
        here = layer_of(module)
        for target in sorted(targets):
            there = layer_of(target)
            if here is not None and there is not None and there > here:
                found.append((module, target))
    return found


def test_casl_is_laid_out_by_layer_and_each_imports_only_the_layers_before_it():
    flat = sorted(p.name for p in (ROOT / "casl").glob("*.py"))
    assert flat == ["__init__.py", "__main__.py", "_moved.py"]  # every module is in a layer
    assert {p.name for p in (ROOT / "casl").iterdir() if (p / "__init__.py").exists()} == set(
        LAYERS
    )
    assert upward_imports(import_graph()) == []


def test_an_import_from_a_later_layer_is_found():
    graph = import_graph({"casl.core.model": "\nfrom casl.learner import fit\n"})
    assert ("casl.core.model", "casl.learner") in upward_imports(graph)
