"""Which tests catch each listed one-line mutation of a core safety behaviour.

    python bench/mutations.py [--only NAME ...] [--all-tests] [--list]

For each mutation in :data:`MUTATIONS`: the source tree is copied to a temporary folder (the
compiled extensions built in place come with it), the one line is replaced there (the line must
occur exactly once, else the mutation is reported as stale), and pytest runs the mutation's test
files (``--all-tests``: the whole non-UI suite) in the copy. It prints the tests that failed, that
is the tests that catch the mutation; a mutation no test catches, or only one, is said plainly.
Run it before a release and say so in the notes (issue 31). A script, not a test: it takes
minutes.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IGNORED = shutil.ignore_patterns(".git", "build", "__pycache__", ".pytest_cache", "*.db", "out")


@dataclass(frozen=True)
class Mutation:
    name: str
    path: str  # relative to the source root
    line: str  # the line as it stands, stripped of its indentation
    mutant: str  # what replaces it (same indentation)
    tests: tuple[str, ...]  # the test files that should catch it


MUTATIONS: tuple[Mutation, ...] = (
    Mutation(
        "contact refinement disabled",
        "casl/learner/fitting.py",
        "if np.any(missed) and cfg.fine_width < 1:",
        "if False:",
        ("tests/test_learner.py",),
    ),
    Mutation(
        "Python rear rows dropped from the step",
        "casl/filter/safety_filter.py",
        "if rear and not c0 > 0.0:  # as in _footprint_rows",
        "if rear:",
        ("tests/test_filter.py", "tests/test_filter_compiled.py"),
    ),
    Mutation(
        "Python rear rows dropped from the built rows",
        "casl/filter/safety_filter.py",
        "if rear and not c0 > 0.0:  # a rear point guards reversing only (casl.filter.sectors)",
        "if rear:",
        ("tests/test_filter.py", "tests/test_verification.py"),
    ),
    Mutation(
        "top speed removed",
        "casl/filter/safety_filter.py",
        "self.u_max[0] = max(min(self.u_max[0], self.top_speed), self.u_min[0])",
        "pass",
        ("tests/test_filter.py", "tests/test_evaluation.py"),
    ),
    Mutation(
        "every contact reported blamed",
        "casl/learner/result.py",
        "return self.contact_h < 0",
        "return self.contact_h <= np.inf",
        ("tests/test_learner.py",),
    ),
    Mutation(
        "filter passes the nominal through",
        "casl/filter/safety_filter.py",
        "if meets or (hold and meets_behind and (u0 <= 0.0 if self._has_rear else u0 == 0.0)):",
        "if True:",
        ("tests/test_filter.py", "tests/test_filter_compiled.py"),
    ),
    Mutation(
        "single integrator's sampled-data check skipped",
        "casl/filter/points.py",
        "if dt is not None and self.held(x, u, floors):",
        "if False:",
        ("tests/test_filter.py", "tests/test_filter_compiled.py", "tests/test_point_drivers.py"),
    ),
    Mutation(
        "single integrator's sampled floor forgets the row",
        "casl/filter/points.py",
        "floors.append(h + dt * (d if d < 0.0 else 0.0))",
        "floors.append(h - 1.0)",
        ("tests/test_filter.py", "tests/test_filter_compiled.py", "tests/test_point_drivers.py"),
    ),
    Mutation(
        "single integrator's h may fall below the level (hold)",
        "casl/filter/points.py",
        "d = alpha * (s if s < 0.0 else 0.0) - HOLD_SLACK",
        "d = alpha * s - HOLD_SLACK",
        ("tests/test_filter.py", "tests/test_filter_compiled.py", "tests/test_point_drivers.py"),
    ),
)


def apply(root: Path, mutation: Mutation) -> None:
    """Replace the mutation's line in the copy at ``root`` (exactly one must match)."""
    path = root / mutation.path
    lines = path.read_text().splitlines(keepends=True)
    hits = [i for i, line in enumerate(lines) if line.strip() == mutation.line]
    if len(hits) != 1:
        raise LookupError(f"{mutation.path}: {len(hits)} lines read {mutation.line!r}")
    old = lines[hits[0]]
    indent = old[: len(old) - len(old.lstrip())]
    lines[hits[0]] = f"{indent}{mutation.mutant}\n"
    path.write_text("".join(lines))


def failing_tests(root: Path, tests: tuple[str, ...]) -> tuple[list[str], float]:
    """The node ids pytest reports as failed or erroring in the copy, and the run's seconds."""
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", *tests],
        cwd=root,
        capture_output=True,
        text=True,
        check=False,
    )
    seconds = time.monotonic() - start
    found = re.findall(r"^(?:FAILED|ERROR) (\S+)", done.stdout, flags=re.MULTILINE)
    return sorted(set(found)), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="names (substrings) of the mutations to run")
    parser.add_argument("--all-tests", action="store_true", help="the whole non-UI suite")
    parser.add_argument("--list", action="store_true", help="list the mutations and stop")
    args = parser.parse_args()
    chosen = [m for m in MUTATIONS if not args.only or any(o in m.name for o in args.only)]
    if args.list:
        for m in chosen:
            print(f"{m.name}: {m.path}: {m.line!r} -> {m.mutant!r}")
        return
    weak = []
    for m in chosen:
        with tempfile.TemporaryDirectory(prefix="casl-mutant-") as tmp:
            root = Path(tmp) / "casl-src"
            shutil.copytree(ROOT, root, ignore=IGNORED)
            try:
                apply(root, m)
            except LookupError as stale:
                print(f"STALE {m.name}: {stale}")
                weak.append(m.name)
                continue
            tests = ("tests", "--ignore=tests/ui") if args.all_tests else m.tests
            caught, seconds = failing_tests(root, tests)
        verdict = (
            "NOT CAUGHT" if not caught else "caught by one test only" if len(caught) == 1 else ""
        )
        print(f"{m.name}: {len(caught)} tests catch it ({seconds:.0f} s) {verdict}".rstrip())
        for node in caught:
            print(f"    {node}")
        if len(caught) < 2:
            weak.append(m.name)
    print(f"{len(chosen) - len(weak)} of {len(chosen)} mutations caught by two tests or more")
    if weak:
        print("weak:", "; ".join(weak))


if __name__ == "__main__":
    main()
