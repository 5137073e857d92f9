"""The module paths casl had before it was laid out by layer (``casl.kernel``, ``casl.sim``,
``casl.verification.floor``, ...), kept working: each is the module at its new path
(``casl.core.kernel``, ...), the same object, so scripts, pickles and the docs' paths still
import. Installed by ``casl/__init__.py``; imports nothing until an old path is asked for.
Also the layer packages' ``__getattr__`` (:func:`submodules`)."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
from collections.abc import Callable

# old path -> new path, of every module or package that moved (its submodules follow)
MOVED: dict[str, str] = {
    "casl.errors": "casl.core.errors",
    "casl.files": "casl.core.files",
    "casl.backends": "casl.core.backends",
    "casl.kernel": "casl.core.kernel",
    "casl.local_kernel": "casl.core.local_kernel",
    "casl.barrier": "casl.core.barrier",
    "casl.model": "casl.core.model",
    "casl.margin_model": "casl.core.margin_model",
    "casl.dynamics": "casl.core.dynamics",
    "casl.world": "casl.data.world",
    "casl.demonstrations": "casl.data.demonstrations",
    "casl.recorded": "casl.data.recorded",
    "casl.importers": "casl.data.importers",
    "casl.rewards": "casl.data.rewards",
    "casl.sim": "casl.simulation.sim",
    "casl.drivers": "casl.simulation.drivers",
    "casl.scenarios": "casl.simulation.scenarios",
    "casl.uncertainty": "casl.active.uncertainty",
    "casl.suggest": "casl.active.suggest",
    "casl.evaluation": "casl.assessment.evaluation",
    "casl.metrics": "casl.assessment.metrics",
    "casl.shared_control": "casl.assessment.shared_control",
    "casl.verification": "casl.assessment.verification",
    "casl.figures": "casl.drawing.figures",
    "casl.render": "casl.drawing.render",
    "casl.level_surface": "casl.drawing.level_surface",
}


def new_path(name: str) -> str | None:
    """The module's path now, for an old ``name`` (or one under a moved package); else None."""
    for old, new in MOVED.items():
        if name == old or name.startswith(old + "."):
            return new + name[len(old) :]
    return None


class _OldPaths(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old path and hands out the module at its new path."""

    def find_spec(
        self, name: str, path: object = None, target: types.ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = new_path(name)
        return None if new is None else importlib.util.spec_from_loader(name, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        new = new_path(spec.name)
        assert new is not None
        module = importlib.import_module(new)
        spec.loader_state = module.__spec__  # the import system sets the old path's spec on it
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        """Nothing runs (the module ran at its new path); it keeps its own spec."""
        assert module.__spec__ is not None
        module.__spec__ = module.__spec__.loader_state


def submodules(package: str) -> Callable[[str], types.ModuleType]:
    """A layer package's ``__getattr__``: a module of the layer read as an attribute
    (``casl.core.kernel`` after ``import casl``) loads on first use."""

    def load(name: str) -> types.ModuleType:
        if name.startswith("__"):
            raise AttributeError(name)
        try:
            return importlib.import_module(f"{package}.{name}")
        except ModuleNotFoundError as error:
            if error.name != f"{package}.{name}":
                raise  # the module is there and something it imports is not
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from error

    return load


def install() -> None:
    if not any(isinstance(f, _OldPaths) for f in sys.meta_path):
        sys.meta_path.insert(0, _OldPaths())
