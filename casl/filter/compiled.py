"""The filter's step compiled (:mod:`casl.filter._step`, plain C on the CPython API), when the
package was built with it: for the unicycle the same rows and the same exact QP as
:meth:`casl.SafetyFilter._footprint_step`, operation for operation, in one call
(:func:`compiled_step`); for the planar single integrator those of
:meth:`casl.filter.points._PointRows.step` (:func:`compiled_point_step`).

A step in Python spends about 13 us in six numpy calls for ``h`` and ``grad h`` at the barrier
points and up to tens of microseconds solving the rows as Python floats; compiled, the whole
step takes a few microseconds (``bench/filter_latency.py``). Python's step stays the reference
and the fallback: where the extension was not built (no C compiler), with ``CASL_PUREPYTHON=1``
(:mod:`casl.core.backends`), for ``SafetyFilter(backend="python")``, or for a model whose centres
lie on no lattice, :func:`compiled_step` gives ``None`` and the filter runs in Python.
The two agree to rounding (``tests/test_filter_compiled.py``).
"""

from __future__ import annotations

import warnings
from types import ModuleType
from typing import Any

import numpy as np

from casl.core.backends import PUREPYTHON, available
from casl.core.kernel import Array
from casl.core.local_kernel import LocalKernel
from casl.filter.sectors import _HeadingSectors

_step: ModuleType | None = None  # CASL_PUREPYTHON=1: the Python step, the extension not imported
if not PUREPYTHON:
    try:
        from casl.filter import _step
    except ImportError:  # built without a C compiler: the Python step
        pass

AVAILABLE = _step is not None  # whether this installation has the compiled step
BACKENDS = available(AVAILABLE)  # what ``SafetyFilter(backend=...)`` can name here


def has_step() -> bool:
    """Whether the compiled step is here, read when asked (a test may stand in another)."""
    return _step is not None


def compiled_step(
    kernel: LocalKernel,
    sectors: _HeadingSectors,
    *,
    bias: float,
    alpha: float,
    level: float,
    recovery: float,
    hold: bool,
    front_level: float | None = None,
    creep: float = 0.0,
    w2: list[float],
    inverse_weights: list[float],
) -> Any | None:
    """The compiled step for this filter's kernel, points and settings, or ``None`` where there
    is none (module docstring). ``front_level``: the own front rim's level where the sectors have
    front points (:class:`casl.filter.FilterConfig`); ``creep``: the creep below the level
    [m/s] (``FilterConfig.creep_speed``), 0 for none; ``w2``: the polygon's weights;
    ``inverse_weights``: one row's."""
    lattices = kernel.lattice_parts()
    if _step is None or lattices is None:
        return None
    tables, cuts = sectors.parts()
    try:
        return _step.Step(
            lattices,
            tables,
            cuts,
            bias,
            alpha,
            alpha * level,
            level,
            recovery,
            float(hold),
            0.0 if front_level is None else float(front_level),
            float(creep),
            w2[0],
            w2[1],
            inverse_weights[0],
            inverse_weights[1],
        )
    except (TypeError, ValueError) as error:  # a stale build, or arrays it cannot read as they are
        warnings.warn(
            f"the compiled filter step refused this model ({error}); filtering in Python",
            RuntimeWarning,
            stacklevel=3,
        )
        return None


def compiled_point_step(
    kernel: LocalKernel,
    offsets: Array,
    *,
    bias: float,
    alpha: float,
    level: float,
    recovery: float,
    hold: bool,
    w2: list[float],
    inverse_weights: list[float],
) -> Any | None:
    """The planar single integrator's compiled step (``_step.PointStep``: ``h`` and ``grad h`` at
    the points ``x + offsets_k`` ``(K, 2)``, then the same QP), or ``None`` where there is none
    (as :func:`compiled_step`)."""
    lattices = kernel.lattice_parts()
    if _step is None or lattices is None:
        return None
    try:
        return _step.PointStep(
            lattices,
            len(offsets),
            np.ascontiguousarray(offsets[:, 0], dtype=np.float64),
            np.ascontiguousarray(offsets[:, 1], dtype=np.float64),
            bias,
            alpha,
            level,
            recovery,
            float(hold),
            w2[0],
            w2[1],
            inverse_weights[0],
            inverse_weights[1],
        )
    except (AttributeError, TypeError, ValueError) as error:  # a stale build, as compiled_step
        warnings.warn(
            f"the compiled filter step refused this model ({error}); filtering in Python",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
