"""The compiled filter step (casl/filter/_step.c) and the verification's per-cell arithmetic
(casl/assessment/verification/_cells_core.c, plain C, behind the Cython module
casl/assessment/verification/_cells.pyx, whose typed memoryviews check the arrays it is given).
Both have a Python twin (casl.filter.compiled, casl.assessment.verification.compiled), but a build
that fails does not fall back to it silently: without a C compiler, install with
``CASL_PUREPYTHON=1`` (no extension is built, and casl runs the Python paths; casl.core.backends),
as msgpack does."""

import os

from setuptools import Extension, setup

PUREPYTHON = os.environ.get("CASL_PUREPYTHON", "").strip() not in ("", "0")

EXTENSIONS = [
    Extension(
        "casl.filter._step",
        sources=["casl/filter/_step.c"],
        # the same arithmetic as the Python step: no fused multiply-adds, no reordering
        extra_compile_args=["-O3", "-ffp-contract=off", "-fno-fast-math"],
    ),
    Extension(
        "casl.assessment.verification._cells",
        sources=[
            "casl/assessment/verification/_cells.pyx",
            "casl/assessment/verification/_cells_core.c",
        ],
        depends=["casl/assessment/verification/_cells_core.h"],
        # Vectorised loops with the same values: no errno from sqrt (its arguments are never
        # negative) and no floating-point traps assumed (selects for the loops' branches).
        extra_compile_args=[
            "-O3",
            "-ffp-contract=off",
            "-fno-fast-math",
            "-fno-math-errno",
            "-fno-trapping-math",
        ],
    ),
]



def extensions() -> list[Extension]:
    """The extensions to build: none for ``CASL_PUREPYTHON=1`` (then Cython is not needed), else
    both, the Cython module translated to C (pyproject.toml's build requirements bring Cython)."""
    if PUREPYTHON:
        return []
    from Cython.Build import cythonize

    return cythonize(EXTENSIONS, compiler_directives={"language_level": "3"})


setup(ext_modules=extensions())
