"""Types of the verification's compiled cells (casl/verification/_cells.c; called by
casl.verification.compiled)."""

from typing import Any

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
    /,
) -> None: ...
def screen(
    terms: Any,
    n: int,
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
    n: int,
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
    n: int,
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
    cells: Any, n: int, tight: Any, rest: Any, learned: Any, level: float, verdict: Any, /
) -> None: ...
