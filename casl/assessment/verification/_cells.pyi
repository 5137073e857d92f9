"""Types of the verification's compiled cells (casl/verification/_cells.pyx over _cells_core.c;
called by casl.assessment.verification.compiled)."""

from typing import Any

FIELDS: tuple[str, ...]  # the fields of expand's output, in _cells_core.h's order
MOST_TRIES: int
CERTIFIED: int  # classify's status codes
VIOLATED: int
UNKNOWN: int
OUTSIDE: int
MOST_ROWS: int

def starts(
    lo: Any,
    cmin: Any,
    cmax: Any,
    smin: Any,
    smax: Any,
    side: float,
    ahead: Any,
    rims: Any,
    x0: float,
    y0: float,
    f: float,
    rows: int,
    cols: int,
    a0: Any,
    b0: Any,
    wa: Any,
    wb: Any,
    /,
) -> None: ...
def windows(
    hlo: Any,
    hhi: Any,
    a0: Any,
    b0: Any,
    wa: Any,
    wb: Any,
    learned: Any,
    out: Any,
    /,
) -> None: ...
def classify(
    fields: Any,
    cols: int,
    x0: float,
    y0: float,
    f: float,
    lo: Any,
    cos: Any,
    sin: Any,
    side: float,
    dth: float,
    ahead: Any,
    rims: Any,
    learned: Any,
    rear: Any,
    tail: float,
    level: float,
    alpha: float,
    recovery: float,
    mode: int,
    tight: Any,
    rest: Any,
    candidates: Any,
    u_min: Any,
    u_max: Any,
    v: Any,
    omega: Any,
    spread: Any,
    by_input: Any,
    by_cell: Any,
    best: Any,
    screen: bool,
    most: int,
    status: Any,
) -> None: ...
def expand(
    fields: Any,
    cols: int,
    x0: float,
    y0: float,
    f: float,
    lo: Any,
    cos: Any,
    sin: Any,
    side: float,
    dth: float,
    ahead: Any,
    rims: Any,
    tail: float,
    out: Any,
    level: float,
    alpha: float,
    below: float,
    terms: Any,
) -> None: ...
def screen(
    terms: Any,
    rows: Any,
    exempt: Any,
    v: Any,
    omega: Any,
    spread: Any,
    lift: Any,
    best: Any,
    /,
) -> None: ...
def bounded(
    cells: Any,
    rows: Any,
    hlo: Any,
    tries: Any,
    candidates: Any,
    by_input: Any,
    by_cell: Any,
    ahead: Any,
    level: float,
    alpha: float,
    recovery: float,
    mode: int,
    side: float,
    dth: float,
    ok: Any,
    near: Any,
    /,
) -> None: ...
def violated(
    cells: Any,
    rows: Any,
    cos: Any,
    sin: Any,
    ahead: Any,
    rims: Any,
    learned: Any,
    rear: Any,
    u_min: Any,
    u_max: Any,
    candidates: Any,
    level: float,
    alpha: float,
    recovery: float,
    most: int,
    out: Any,
    /,
) -> None: ...
def feasible_rows(c: Any, d: Any, used: Any, u_min: Any, u_max: Any, out: Any, /) -> None: ...
def tighten(
    cells: Any, tight: Any, rest: Any, learned: Any, level: float, verdict: Any, /
) -> None: ...
