"""Which implementation runs the two compiled pieces (the filter's step, the verification's
cells): the C extension or the Python/numpy reference, chosen explicitly.

``backend=`` on :class:`casl.SafetyFilter` and :class:`casl.VerifyConfig` takes one of
:data:`BACKENDS`: ``"auto"`` (compiled where this installation has it, else Python), or one of
them by name; asking for ``"compiled"`` where it is missing raises
:class:`~casl.core.errors.BackendUnavailable` instead of running slower unnoticed. Which are
present: ``casl.filter.available_backends()`` and
``casl.assessment.verification.available_backends()`` (a registry as qpsolvers'
``available_solvers``).

The environment switch ``CASL_PUREPYTHON=1`` makes the installation pure Python: casl does not
import its extensions at all (``AVAILABLE`` is false in both compiled modules), and ``setup.py``
builds none (without it, a failed build fails the install rather than dropping the extension
silently). The test suite runs once without and once with it (``.ci/run``).
"""

from __future__ import annotations

import os
from typing import Literal

from casl.core.errors import BackendUnavailable

Backend = Literal["auto", "compiled", "python"]
BACKENDS: tuple[Backend, ...] = ("auto", "compiled", "python")
PUREPYTHON = os.environ.get("CASL_PUREPYTHON", "").strip() not in ("", "0")


def available(compiled: bool) -> tuple[str, ...]:
    """The implementations present: ``("compiled", "python")``, or ``("python",)``."""
    return ("compiled", "python") if compiled else ("python",)


def use_compiled(backend: str, compiled: bool, what: str) -> bool:
    """Whether ``backend`` runs ``what`` compiled, given whether the extension is present
    (``compiled``); ``"compiled"`` where it is not raises :class:`BackendUnavailable`."""
    if backend not in BACKENDS:
        raise BackendUnavailable(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "compiled" and not compiled:
        why = "CASL_PUREPYTHON is set" if PUREPYTHON else "this installation was built without it"
        raise BackendUnavailable(f"the compiled {what} is not available ({why}); use 'python'")
    return backend != "python" and compiled


__all__ = ["BACKENDS", "PUREPYTHON", "Backend", "available", "use_compiled"]
