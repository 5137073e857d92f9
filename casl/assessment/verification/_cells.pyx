# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False
"""The verification's per-cell arithmetic compiled (casl/verification/_cells_core.c, plain C):
this module checks the caller's arrays and calls it with the interpreter's lock released.
Typed memoryviews check each array's dtype, dimensions and C order; the checks here, the sizes
that must agree and the indices that must lie in range, so that the C code never reads past an
array's end. casl.verification.compiled is its Python face (and says what each step is for)."""

from libc.stddef cimport ptrdiff_t
from libc.stdint cimport int64_t


cdef extern from "_cells_core.h" nogil:
    enum:
        CELLS_N_OUT
        CELLS_SCREEN_TERMS
        CELLS_MOST_TRIES
        CELLS_MOST_ROWS
        CELLS_OK
        CELLS_OFF_GRID
        CELLS_NO_MEMORY
        CELLS_CERTIFIED
        CELLS_VIOLATED
        CELLS_UNKNOWN
        CELLS_OUTSIDE
    const char *cells_field_names[]

    ctypedef struct cells_floor:
        const double *h
        const double *gx
        const double *gy
        const double *hxx
        const double *hxy
        const double *hyy
        const double *third
        const double *m
        const double *t
        ptrdiff_t rows, cols
        double x0, y0, f

    ctypedef struct cells_points:
        const double *ahead
        const double *rims
        const unsigned char *learned
        const unsigned char *rear
        ptrdiff_t k

    ctypedef struct cells_rule:
        double level, alpha, recovery
        int mode
        const double *u_min
        const double *u_max
        const double *candidates
        ptrdiff_t u

    int cells_expand(const cells_floor *fl, const cells_points *p, const double *lo,
                     const double *cos, const double *sin, ptrdiff_t n, double side, double dth,
                     double tail, double level, double alpha, double below, double *out,
                     float *terms)
    int cells_screen(const float *terms, ptrdiff_t k, const int64_t *rows, ptrdiff_t nb,
                     const float *exempt, const float *v, const float *omega, const float *spread,
                     const float *lift, ptrdiff_t u, int64_t *best, ptrdiff_t m)
    int cells_bounded(const double *X, ptrdiff_t n, ptrdiff_t k, const int64_t *rows,
                      ptrdiff_t nb, const double *hlo, const int64_t *tries, ptrdiff_t m,
                      const cells_rule *r, const float *by_input, const float *by_cell,
                      const double *ahead, double side, double dth, unsigned char *ok,
                      unsigned char *near)
    void cells_violated(const double *X, ptrdiff_t n, const int64_t *rows, ptrdiff_t nb,
                        const double *cos, const double *sin, const cells_points *p,
                        const cells_rule *r, int most, unsigned char *out)
    void cells_feasible_rows(const double *c, const double *d, const unsigned char *used,
                             ptrdiff_t n, ptrdiff_t k, const double *u_min, const double *u_max,
                             unsigned char *out)
    void cells_tighten(double *X, ptrdiff_t n, ptrdiff_t k, double *tight, const int64_t *rest,
                       const unsigned char *learned, double level, unsigned char *verdict)
    int cells_starts(const double *lo, const double *cmin, const double *cmax,
                     const double *smin, const double *smax, ptrdiff_t n, double side,
                     const double *ahead, const double *rims, ptrdiff_t k, double x0, double y0,
                     double f, ptrdiff_t rows, ptrdiff_t cols, int64_t *a0, int64_t *b0,
                     int64_t *wa, int64_t *wb)
    void cells_windows(const double *hlo, const double *hhi, ptrdiff_t rows, ptrdiff_t cols,
                       const int64_t *a0, const int64_t *b0, const int64_t *wa,
                       const int64_t *wb, const unsigned char *learned, ptrdiff_t n, ptrdiff_t k,
                       double *out)
    int cells_classify(const cells_floor *fl, const cells_points *p, const cells_rule *r,
                       const double *lo, const double *cos, const double *sin, ptrdiff_t n,
                       double side, double dth, double tail, double *tight, const int64_t *rest,
                       const float *v, const float *omega, const float *spread,
                       const float *by_input, const float *by_cell, int64_t *best, ptrdiff_t m,
                       int screen, int most, unsigned char *status)

# The fields of expand's output (CELLS_N_OUT, n, K), in its order: _Cells' names, then h's range
# (hlo, hhi). Read from _cells_core.h, where the order is written once.
FIELDS = tuple(cells_field_names[i].decode() for i in range(CELLS_N_OUT))
MOST_TRIES = CELLS_MOST_TRIES
# classify's status codes (compiled.py maps them to casl.verification.config's by these names)
CERTIFIED, VIOLATED = CELLS_CERTIFIED, CELLS_VIOLATED
UNKNOWN, OUTSIDE = CELLS_UNKNOWN, CELLS_OUTSIDE
MOST_ROWS = CELLS_MOST_ROWS


cdef int _size(Py_ssize_t got, Py_ssize_t want, str what) except -1:
    """Refuse an array whose size ``got`` along some axis is not ``want``."""
    if got != want:
        raise ValueError(f"{what}: {got} along an axis, expected {want}")
    return 0


cdef int _done(int code, str off) except -1:
    """Turn the C code's return into the exception it stands for."""
    if code == CELLS_NO_MEMORY:
        raise MemoryError()
    if code == CELLS_OFF_GRID:
        raise IndexError(off)
    return 0


cdef int _in_range(const int64_t[::1] index, Py_ssize_t end, str what) except -1:
    """Refuse an index outside ``0 .. end - 1`` (the C code reads the rows they name)."""
    cdef Py_ssize_t q
    cdef int bad = 0
    for q in range(index.shape[0]):
        bad |= index[q] < 0 or index[q] >= end
    if bad:
        raise IndexError(f"{what} out of range")
    return 0


cdef int _in_range2(const int64_t[:, ::1] index, Py_ssize_t end, str what) except -1:
    """_in_range for a 2-D index array."""
    cdef Py_ssize_t q, r
    cdef int bad = 0
    for q in range(index.shape[0]):
        for r in range(index.shape[1]):
            bad |= index[q, r] < 0 or index[q, r] >= end
    if bad:
        raise IndexError(f"{what} out of range")
    return 0


cdef const double *_row(const double[:, ::1] fields, Py_ssize_t i) except NULL:
    """Field ``i``'s row of the floor pack (refused if the pack has no such row)."""
    if not 0 <= i < fields.shape[0]:
        raise ValueError(f"fields: no row {i} in {fields.shape[0]}")
    return &fields[i, 0]


cdef cells_floor _floor(const double[:, ::1] fields, Py_ssize_t cols, double x0, double y0,
                        double f) except *:
    """The floor pack's rows by name, at floor._Pack's own indices (the one place of their
    order), and its grid."""
    from casl.verification import floor as pack

    cdef Py_ssize_t nodes = fields.shape[1]
    if cols <= 0 or nodes % cols != 0 or nodes > 2**31 - 1:
        raise ValueError("fields: not a whole number of grid rows, < 2^31 nodes")
    cdef cells_floor fl
    fl.h = _row(fields, pack._H)
    fl.gx = _row(fields, pack._GX)
    fl.gy = _row(fields, pack._GY)
    fl.hxx = _row(fields, pack._HXX)
    fl.hxy = _row(fields, pack._HXY)
    fl.hyy = _row(fields, pack._HYY)
    fl.third = _row(fields, pack._THIRD)
    fl.m = _row(fields, pack._M)
    fl.t = _row(fields, pack._T)
    fl.rows = nodes // cols
    fl.cols = cols
    fl.x0, fl.y0, fl.f = x0, y0, f
    return fl


cdef cells_points _points(const double[::1] ahead, const double[:, ::1] rims,
                          const unsigned char[::1] learned,
                          const unsigned char[::1] rear) except *:
    """The barrier points (``learned``, ``rear``: None where the step reads no flags)."""
    cdef Py_ssize_t k = ahead.shape[0]
    _size(rims.shape[0], k, "rims")
    _size(rims.shape[1], 2, "rims")
    cdef cells_points p
    p.ahead, p.rims, p.k = &ahead[0], &rims[0, 0], k
    p.learned = p.rear = NULL
    if learned is not None:
        _size(learned.shape[0], k, "learned")
        _size(rear.shape[0], k, "rear")
        p.learned, p.rear = &learned[0], &rear[0]
    return p


cdef cells_rule _rule(double level, double alpha, double recovery, int mode,
                      const double[::1] u_min, const double[::1] u_max,
                      const double[:, ::1] candidates) except *:
    """The filter's rule (``u_min``, ``u_max``: None where the step reads no box)."""
    if mode < 0 or mode > 2:
        raise ValueError("mode: 0, 1 or 2")
    cdef cells_rule r
    r.level, r.alpha, r.recovery, r.mode = level, alpha, recovery, mode
    _size(candidates.shape[1], 2, "candidates")
    r.candidates, r.u = &candidates[0, 0], candidates.shape[0]
    r.u_min = r.u_max = NULL
    if u_min is not None:
        _size(u_min.shape[0], 2, "u_min")
        _size(u_max.shape[0], 2, "u_max")
        r.u_min, r.u_max = &u_min[0], &u_max[0]
    return r


def expand(const double[:, ::1] fields not None, Py_ssize_t cols, double x0, double y0, double f,
           const double[:, ::1] lo not None, const double[::1] cos not None,
           const double[::1] sin not None, double side, double dth,
           const double[::1] ahead not None, const double[:, ::1] rims not None, double tail,
           double[:, :, ::1] out not None, double level, double alpha, double below,
           float[:, :, ::1] terms not None):
    """The Taylor data and h's range at every (cell, point) into ``out`` (bounds._expand,
    _h_range) and the screen's coefficients into ``terms``. IndexError for a point off the
    floor's grid."""
    cdef cells_floor fl = _floor(fields, cols, x0, y0, f)
    cdef cells_points p = _points(ahead, rims, None, None)
    cdef Py_ssize_t n = lo.shape[0], k = p.k
    _size(lo.shape[1], 3, "lo")
    _size(cos.shape[0], n, "cos")
    _size(sin.shape[0], n, "sin")
    _size(out.shape[0], CELLS_N_OUT, "out")
    _size(out.shape[1], n, "out")
    _size(out.shape[2], k, "out")
    _size(terms.shape[0], n, "terms")
    _size(terms.shape[1], k, "terms")
    _size(terms.shape[2], CELLS_SCREEN_TERMS, "terms")
    cdef int code
    with nogil:
        code = cells_expand(&fl, &p, &lo[0, 0], &cos[0], &sin[0], n, side, dth, tail, level,
                            alpha, below, &out[0, 0, 0], &terms[0, 0, 0])
    _done(code, "a barrier point lies off the floor's grid")


def screen(const float[:, :, ::1] terms not None, const int64_t[::1] rows not None,
           const float[:, ::1] exempt not None, const float[::1] v not None,
           const float[::1] omega not None, const float[:, ::1] spread not None,
           const float[:, ::1] lift not None, int64_t[:, ::1] best not None):
    """For the cells ``rows`` of expand's ``terms``: each one's ``m`` best candidates into
    ``best`` (bounds._screen, then bounds._best)."""
    cdef Py_ssize_t k = terms.shape[1], nb = rows.shape[0], u = v.shape[0], m = best.shape[1]
    _size(terms.shape[2], CELLS_SCREEN_TERMS, "terms")
    _size(exempt.shape[0], nb, "exempt")
    _size(exempt.shape[1], k, "exempt")
    _size(omega.shape[0], u, "omega")
    _size(spread.shape[0], k, "spread")
    _size(spread.shape[1], u, "spread")
    _size(lift.shape[0], k, "lift")
    _size(lift.shape[1], u, "lift")
    _size(best.shape[0], nb, "best")
    if nb and (m < 1 or m > CELLS_MOST_TRIES or m > u):
        raise ValueError(f"best: 1 to {CELLS_MOST_TRIES} candidates, at most the {u} given")
    _in_range(rows, terms.shape[0], "rows")
    cdef int code
    with nogil:
        code = cells_screen(&terms[0, 0, 0], k, &rows[0], nb, &exempt[0, 0], &v[0], &omega[0],
                            &spread[0, 0], &lift[0, 0], u, &best[0, 0], m)
    _done(code, "")


def bounded(const double[:, :, ::1] cells not None, const int64_t[::1] rows not None,
            const double[:, ::1] hlo not None, const int64_t[:, ::1] tries not None,
            const double[:, ::1] candidates not None, const float[:, ::1] by_input not None,
            const float[:, ::1] by_cell not None, const double[::1] ahead not None, double level,
            double alpha, double recovery, int mode, double side, double dth,
            unsigned char[::1] ok not None, unsigned char[::1] near not None):
    """For each band cell (``rows`` of expand's ``cells``): whether some tried input's row
    bounds are >= 0 at every point (``ok``), and whether some tried input's rows at the centre
    are (``near``)."""
    cdef cells_rule r = _rule(level, alpha, recovery, mode, None, None, candidates)
    cdef Py_ssize_t n = cells.shape[1], k = ahead.shape[0], nb = rows.shape[0]
    cdef Py_ssize_t m = tries.shape[1]
    _size(cells.shape[0], CELLS_N_OUT, "cells")
    _size(cells.shape[2], k, "cells")
    _size(hlo.shape[0], nb, "hlo")
    _size(hlo.shape[1], k, "hlo")
    _size(tries.shape[0], nb, "tries")
    _size(by_input.shape[0], k, "by_input")
    _size(by_input.shape[1], r.u, "by_input")
    _size(by_cell.shape[0], nb, "by_cell")
    _size(by_cell.shape[1], k, "by_cell")
    _size(ok.shape[0], nb, "ok")
    _size(near.shape[0], nb, "near")
    _in_range(rows, n, "rows")
    _in_range2(tries, r.u, "tries")
    cdef int code
    with nogil:
        code = cells_bounded(&cells[0, 0, 0], n, k, &rows[0], nb, &hlo[0, 0], &tries[0, 0], m,
                             &r, &by_input[0, 0], &by_cell[0, 0], &ahead[0], side, dth, &ok[0],
                             &near[0])
    _done(code, "")


def violated(const double[:, :, ::1] cells not None, const int64_t[::1] rows not None,
             const double[::1] cos not None, const double[::1] sin not None,
             const double[::1] ahead not None, const double[:, ::1] rims not None,
             const unsigned char[::1] learned not None, const unsigned char[::1] rear not None,
             const double[::1] u_min not None, const double[::1] u_max not None,
             const double[:, ::1] candidates not None, double level, double alpha, double recovery,
             int most, unsigned char[::1] out not None):
    """classify._violated at the cells ``rows`` of expand's ``cells`` (their centre states'
    heading ``cos``, ``sin``), with the ``most`` tightest rows (at most MOST_ROWS)."""
    if most < 1 or most > CELLS_MOST_ROWS:
        raise ValueError(f"most: 1 to {CELLS_MOST_ROWS} rows")
    cdef cells_points p = _points(ahead, rims, learned, rear)
    cdef cells_rule r = _rule(level, alpha, recovery, 0, u_min, u_max, candidates)
    cdef Py_ssize_t n = cells.shape[1], nb = rows.shape[0]
    _size(cells.shape[0], CELLS_N_OUT, "cells")
    _size(cells.shape[2], p.k, "cells")
    _size(cos.shape[0], nb, "cos")
    _size(sin.shape[0], nb, "sin")
    _size(out.shape[0], nb, "out")
    _in_range(rows, n, "rows")
    with nogil:
        cells_violated(&cells[0, 0, 0], n, &rows[0], nb, &cos[0], &sin[0], &p, &r, most, &out[0])


def feasible_rows(const double[:, :, ::1] c not None, const double[:, ::1] d not None,
                  const unsigned char[:, ::1] used not None, const double[::1] u_min not None,
                  const double[::1] u_max not None, unsigned char[::1] out not None):
    """rows.feasible_rows for ``n`` states of at most MOST_ROWS rows each, as the violation
    search tests them."""
    cdef Py_ssize_t n = d.shape[0], k = d.shape[1]
    _size(c.shape[0], n, "c")
    _size(c.shape[1], k, "c")
    _size(c.shape[2], 2, "c")
    _size(used.shape[0], n, "used")
    _size(used.shape[1], k, "used")
    _size(u_min.shape[0], 2, "u_min")
    _size(u_max.shape[0], 2, "u_max")
    _size(out.shape[0], n, "out")
    if k > CELLS_MOST_ROWS:
        raise ValueError(f"at most {CELLS_MOST_ROWS} rows per state")
    with nogil:
        cells_feasible_rows(&c[0, 0, 0], &d[0, 0], &used[0, 0], n, k, &u_min[0], &u_max[0],
                            &out[0])


def tighten(double[:, :, ::1] cells not None, double[:, ::1] tight not None,
            const int64_t[::1] rest not None, const unsigned char[::1] learned not None,
            double level, unsigned char[::1] verdict not None):
    """h's range of expand's ``cells`` narrowed by the rows ``rest`` of ``tight``, in place
    (classify._classify); ``verdict``: 1 outside, 2 stopping serves, else 0."""
    cdef Py_ssize_t n = cells.shape[1], k = learned.shape[0]
    _size(cells.shape[0], CELLS_N_OUT, "cells")
    _size(cells.shape[2], k, "cells")
    _size(tight.shape[1], k, "tight")
    _size(rest.shape[0], n, "rest")
    _size(verdict.shape[0], n, "verdict")
    _in_range(rest, tight.shape[0], "rest")
    with nogil:
        cells_tighten(&cells[0, 0, 0], n, k, &tight[0, 0], &rest[0], &learned[0], level,
                      &verdict[0])


def starts(const double[:, ::1] lo not None, const double[::1] cmin not None,
           const double[::1] cmax not None, const double[::1] smin not None,
           const double[::1] smax not None, double side, const double[::1] ahead not None,
           const double[:, ::1] rims not None, double x0, double y0, double f, Py_ssize_t rows,
           Py_ssize_t cols, int64_t[:, ::1] a0 not None, int64_t[:, ::1] b0 not None,
           int64_t[::1] wa not None, int64_t[::1] wb not None):
    """floor._square_range's windows for the cells ``lo`` of one heading sector: each point's
    first square (``a0``, ``b0``) and the most squares a cell's box spans (``wa``, ``wb``).
    IndexError for a box starting off the floor."""
    cdef cells_points p = _points(ahead, rims, None, None)
    cdef Py_ssize_t n = lo.shape[0], k = p.k
    _size(lo.shape[1], 3, "lo")
    _size(cmin.shape[0], n, "cmin")
    _size(cmax.shape[0], n, "cmax")
    _size(smin.shape[0], n, "smin")
    _size(smax.shape[0], n, "smax")
    _size(a0.shape[0], n, "a0")
    _size(a0.shape[1], k, "a0")
    _size(b0.shape[0], n, "b0")
    _size(b0.shape[1], k, "b0")
    _size(wa.shape[0], k, "wa")
    _size(wb.shape[0], k, "wb")
    cdef int code
    with nogil:
        code = cells_starts(&lo[0, 0], &cmin[0], &cmax[0], &smin[0], &smax[0], n, side,
                            &ahead[0], &rims[0, 0], k, x0, y0, f, rows, cols, &a0[0, 0],
                            &b0[0, 0], &wa[0], &wb[0])
    _done(code, "a window starts off the floor")


def windows(const double[:, ::1] hlo not None, const double[:, ::1] hhi not None,
            const int64_t[:, ::1] a0 not None, const int64_t[:, ::1] b0 not None,
            const int64_t[::1] wa not None, const int64_t[::1] wb not None,
            const unsigned char[::1] learned not None, double[:, ::1] out not None):
    """Per cell and point: the largest ``hhi`` (learned points) or least ``hlo`` over its
    window of the floor's squares (floor._square_range)."""
    cdef Py_ssize_t rows = hlo.shape[0], cols = hlo.shape[1], n = a0.shape[0]
    cdef Py_ssize_t k = learned.shape[0], q
    _size(hhi.shape[0], rows, "hhi")
    _size(hhi.shape[1], cols, "hhi")
    _size(a0.shape[0], n, "a0")
    _size(a0.shape[1], k, "a0")
    _size(b0.shape[0], n, "b0")
    _size(b0.shape[1], k, "b0")
    _size(out.shape[0], n, "out")
    _size(out.shape[1], k, "out")
    _size(wa.shape[0], k, "wa")
    _size(wb.shape[0], k, "wb")
    for q in range(k):
        if wa[q] < 1 or wb[q] < 1:
            raise ValueError("windows: at least one square a side")
    cdef Py_ssize_t i
    cdef int bad = 0
    for i in range(n):
        for q in range(k):
            bad |= a0[i, q] < 0 or a0[i, q] >= rows or b0[i, q] < 0 or b0[i, q] >= cols
    if bad:
        raise IndexError("a window starts off the floor")
    with nogil:
        cells_windows(&hlo[0, 0], &hhi[0, 0], rows, cols, &a0[0, 0], &b0[0, 0], &wa[0], &wb[0],
                      &learned[0], n, k, &out[0, 0])


def classify(const double[:, ::1] fields not None, Py_ssize_t cols, double x0, double y0, double f,
             const double[:, ::1] lo not None, const double[::1] cos not None,
             const double[::1] sin not None, double side, double dth,
             const double[::1] ahead not None, const double[:, ::1] rims not None,
             const unsigned char[::1] learned not None, const unsigned char[::1] rear not None,
             double tail, double level, double alpha, double recovery, int mode,
             double[:, ::1] tight not None, const int64_t[::1] rest not None,
             const double[:, ::1] candidates not None, const double[::1] u_min not None,
             const double[::1] u_max not None, const float[::1] v not None,
             const float[::1] omega not None, const float[:, ::1] spread not None,
             const float[:, ::1] by_input not None, const float[:, ::1] by_cell not None,
             int64_t[:, ::1] best not None, bint screen, int most,
             unsigned char[::1] status not None):
    """classify._classify's cells past the squares' bounds, each from its Taylor data to its
    status in one pass (expand, tighten, screen unless ``best`` is given, bounded, violated).
    IndexError for a point off the floor."""
    cdef cells_floor fl = _floor(fields, cols, x0, y0, f)
    cdef cells_points p = _points(ahead, rims, learned, rear)
    cdef cells_rule r = _rule(level, alpha, recovery, mode, u_min, u_max, candidates)
    cdef Py_ssize_t n = lo.shape[0], k = p.k, u = r.u, m = best.shape[1]
    _size(lo.shape[1], 3, "lo")
    _size(cos.shape[0], n, "cos")
    _size(sin.shape[0], n, "sin")
    _size(tight.shape[1], k, "tight")
    _size(rest.shape[0], n, "rest")
    _size(v.shape[0], u, "v")
    _size(omega.shape[0], u, "omega")
    _size(spread.shape[0], k, "spread")
    _size(spread.shape[1], u, "spread")
    _size(by_input.shape[0], k, "by_input")
    _size(by_input.shape[1], u, "by_input")
    _size(by_cell.shape[0], n, "by_cell")
    _size(by_cell.shape[1], k, "by_cell")
    _size(best.shape[0], n, "best")
    _size(status.shape[0], n, "status")
    if most < 1 or most > CELLS_MOST_ROWS or (n and (m < 1 or m > CELLS_MOST_TRIES or m > u)):
        raise ValueError(
            f"mode 0 to 2, most 1 to {CELLS_MOST_ROWS} rows, 1 to {CELLS_MOST_TRIES} tries of {u}"
        )
    _in_range(rest, tight.shape[0], "rest")
    if not screen:
        _in_range2(best, u, "best")
    cdef int code
    with nogil:
        code = cells_classify(&fl, &p, &r, &lo[0, 0], &cos[0], &sin[0], n, side, dth, tail,
                              &tight[0, 0], &rest[0], &v[0], &omega[0], &spread[0, 0],
                              &by_input[0, 0], &by_cell[0, 0], &best[0, 0], m, screen, most,
                              &status[0])
    _done(code, "a barrier point lies off the floor's grid")
