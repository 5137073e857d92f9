"""The compiled filter step (casl/filter/_step.c) and the verification's per-cell arithmetic
(casl/verification/_cells.c): optional, so that a machine without a C compiler still installs
casl, with both in Python (casl.filter.compiled, casl.verification.compiled)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "casl.filter._step",
            sources=["casl/filter/_step.c"],
            # the same arithmetic as the Python step: no fused multiply-adds, no reordering
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-fast-math"],
            optional=True,
        ),
        Extension(
            "casl.verification._cells",
            sources=["casl/verification/_cells.c"],
            # Vectorised loops with the same values: no errno from sqrt (its arguments are never
            # negative) and no floating-point traps assumed (selects for the loops' branches).
            extra_compile_args=[
                "-O3",
                "-ffp-contract=off",
                "-fno-fast-math",
                "-fno-math-errno",
                "-fno-trapping-math",
            ],
            optional=True,
        ),
    ]
)
