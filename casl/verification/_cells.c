/* The verification's per-cell arithmetic compiled (casl/verification/compiled.py calls it):
 * - expand: the Taylor data and range of h at each barrier point of each cell's centre state
 *   (casl.verification.bounds._expand, _h_range) and the screen's coefficients (bounds._screen);
 * - tighten: that range narrowed by the squares' bounds, and the outside / stopping verdicts
 *   (classify._classify);
 * - screen: each cell's best candidate inputs by the single-precision screen (bounds._screen,
 *   bounds._best);
 * - bounded: whether some tried input's row bounds hold at every point (bounds._row_bounds,
 *   reduced over the points and the inputs);
 * - violated: the violation search with its exact vertex test (classify._violated,
 *   rows.feasible_rows; feasible_rows alone for the tests);
 * - classify: all of them on one cell at a time (classify._band's steps), what the verification
 *   runs; the steps alone are what the tests hold to numpy one by one;
 * - starts, windows: the floor's squares a top cell's boxes cover, and the extremes of h's
 *   bounds over them (floor._square_range).
 *
 * The same formulas as the numpy code, operation for operation and in the same order (built with
 * no fused multiply-adds; the loops vectorised with the same operations on each element), so the
 * two agree to rounding and give every cell the same status (tests/test_verification_compiled.py):
 * the numpy code stays the reference and the fallback of an install without a C compiler. The
 * point of this file is memory, not arithmetic: numpy makes a temporary array of every cell and
 * point for each of the ~150 operations; here each (cell, point) is done in registers, each
 * cell's data stays in the cache from its expansion to its status, and the (cells, inputs,
 * points) bounds are never stored, only their verdict.
 *
 * Plain C on the CPython API and the buffer protocol (no numpy headers). The arrays are the
 * caller's, C-contiguous float64 (the screen's float32, indices int64); the interpreter's lock
 * is released during the loops, so the verification's threads run them side by side.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <limits.h>
#include <stdint.h>

enum { SCREEN_TERMS = 4 }; /* bounds._screen's coefficients per (cell, point) */
enum { MOST_TRIES = 8 };    /* the most candidates screen keeps per cell (classify.TRIES) */
/* The fields of the output of expand, (N_OUT, n, K), in casl/verification/compiled.py's order. */
enum {
    HC, GE, GP, GX, GY, HEP, HPP, HEX, HEY, HPX, HPY, EH, EG, EHH, MM, TT, GG, HLO, HHI, N_OUT
};
/* The floor pack's fields, (9, nodes): casl.verification.floor._H ... _T. */
enum { F_H, F_GX, F_GY, F_HXX, F_HXY, F_HYY, F_THIRD, F_M, F_T, N_FIELDS };

static int sized(const Py_buffer *b, Py_ssize_t items, Py_ssize_t itemsize, const char *what) {
    if (b->len != items * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", what, b->len,
                     items * itemsize);
        return 0;
    }
    return 1;
}

/* np.maximum / np.minimum (NaN wins) as selects, so that the loops using them vectorise. */
static inline double sel_max(double a, double b) {
    return a != a ? a : (b != b ? b : (a > b ? a : b));
}
static inline double sel_min(double a, double b) {
    return a != a ? a : (b != b ? b : (a < b ? a : b));
}

/* Where the compiler can pick the widest vectors at run time (GCC or clang on x86-64 Linux), the
 * points' arithmetic has an AVX2 version beside the baseline one: the same operations on each
 * element, so the same values bit for bit, four points per instruction. */
#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__)
#define WIDEST __attribute__((target_clones("avx2", "default")))
#else
#define WIDEST
#endif

/* The Taylor data of one cell's k points (cos, sin: its heading's) from their nodes (node[j], at
 * offsets dx[j], dy[j]); O: the cell's first point of field 0, the fields nk apart. */
WIDEST static void cell_points(const double *restrict F, Py_ssize_t nodes,
                               const int *restrict node, const double *restrict dx_,
                               const double *restrict dy_, const double *restrict A, Py_ssize_t k,
                               double c, double s, double side, double dth, double tail,
                               double *restrict O, Py_ssize_t nk) {
    const double half = side / 2, r_th = dth / 2;
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC ivdep /* the fields' stores never overlap (nk >= k): vectorise without alias checks */
#endif
    for (Py_ssize_t j = 0; j < k; j++) {
        const double ell = A[j], dx = dx_[j], dy = dy_[j];
        const Py_ssize_t at = (Py_ssize_t)node[j];
        const double h = F[F_H * nodes + at], gx0 = F[F_GX * nodes + at];
        const double gy0 = F[F_GY * nodes + at], hxx = F[F_HXX * nodes + at];
        const double hxy = F[F_HXY * nodes + at], hyy = F[F_HYY * nodes + at];
        const double third = F[F_THIRD * nodes + at], m = F[F_M * nodes + at];
        const double gx = gx0 + hxx * dx + hxy * dy;
        const double gy = gy0 + hxy * dx + hyy * dy;
        const double hc = h + (gx0 + gx) * (dx / 2) + (gy0 + gy) * (dy / 2);
        const double d2 = dx * dx + dy * dy;
        const double hex = hxx * c + hxy * s, hey = hxy * c + hyy * s;
        const double hpx = hxy * c - hxx * s, hpy = hyy * c - hxy * s;
        const double eg = third * d2 / 2 + tail;
        const double rho = side / sqrt(2.0) + ell * dth / 2;
        const double gp = gy * c - gx * s;
        const double eh = third * d2 * sqrt(d2) / 6 + tail;
        const double g = sqrt(gx * gx + gy * gy) + eg + m * rho;
        O[HC * nk + j] = hc;
        O[GE * nk + j] = gx * c + gy * s;
        O[GP * nk + j] = gp;
        O[GX * nk + j] = gx;
        O[GY * nk + j] = gy;
        O[HEP * nk + j] = hpx * c + hpy * s;
        O[HPP * nk + j] = hpy * c - hpx * s;
        O[HEX * nk + j] = hex;
        O[HEY * nk + j] = hey;
        O[HPX * nk + j] = hpx;
        O[HPY * nk + j] = hpy;
        O[EH * nk + j] = eh;
        O[EG * nk + j] = eg;
        O[EHH * nk + j] = third * sqrt(d2) + tail;
        O[MM * nk + j] = m;
        O[TT * nk + j] = F[F_T * nodes + at];
        O[GG * nk + j] = g;
        /* _h_range */
        const double spread = eh + (fabs(gx) + fabs(gy) + 2 * eg) * half +
                              ell * (fabs(gp) + eg) * r_th +
                              (m * (rho * rho) + g * ell * (r_th * r_th)) / 2;
        O[HLO * nk + j] = hc - spread;
        O[HHI * nk + j] = hc + spread;
    }
}

/* Each of a cell's k points (centre cx, cy; heading cos c, sin s): its nearest floor node, as
 * node = a cols + b (int: the floor has fewer than 2^31 nodes), and its offset from it; 1 if a
 * point lies off the grid (its node then clamped to 0, so nothing reads out of bounds). */
WIDEST static int cell_nodes(double cx, double cy, double c, double s, const double *restrict A,
                             const double *restrict R, Py_ssize_t k, double x0, double y0,
                             double f, double rows, int cols, int *restrict node,
                             double *restrict dx, double *restrict dy) {
    int off = 0;
    for (Py_ssize_t j = 0; j < k; j++) {
        const double ell = A[j];
        const double px = cx + ell * c + R[2 * j], py = cy + ell * s + R[2 * j + 1];
        const double fa = floor((px - x0) / f + 0.5), fb = floor((py - y0) / f + 0.5);
        const int in = (fa >= 0) & (fa < rows) & (fb >= 0) & (fb < (double)cols);
        off |= !in;
        const int ia = (int)(in ? fa : 0.0), ib = (int)(in ? fb : 0.0);
        dx[j] = px - (x0 + f * (double)ia);
        dy[j] = py - (y0 + f * (double)ib);
        node[j] = ia * cols + ib;
    }
    return off;
}

/* bounds._screen_terms of one cell's k points (O: its first point of field 0, fields nk apart)
 * into t (k, 4). */
static void cell_terms(const double *restrict O, Py_ssize_t nk, const double *restrict A,
                       Py_ssize_t k, double side, double dth, double level, double alpha,
                       double below, float *restrict t) {
    const double r_xy = side / sqrt(2.0), r_th = dth / 2;
    for (Py_ssize_t j = 0; j < k; j++, t += SCREEN_TERMS) {
        const double rho = side / sqrt(2.0) + A[j] * dth / 2, sl = O[HC * nk + j] - level;
        t[0] = (float)O[GE * nk + j];
        t[1] = (float)(A[j] * O[GP * nk + j]);
        t[2] = (float)(sl >= 0 ? alpha * sl : below * sl);
        t[3] = (float)(O[TT * nk + j] * (rho * rho) + 2 * O[MM * nk + j] * r_xy * r_th +
                       O[GG * nk + j] * (r_th * r_th));
    }
}

/* expand(fields, cols, x0, y0, f, lo, cos, sin, side, dth, ahead, rims, tail, out, level, alpha,
 * below, terms): the Taylor data of every (cell, point) into out, and into terms (n, K, 4),
 * float32, the screen's coefficients (phi: alpha above the level, below under it).
 * Raises IndexError for a point off the floor's grid. */
static PyObject *cells_expand(PyObject *self, PyObject *args) {
    Py_buffer fields, lo, cs, sn, ahead, rims, out;
    Py_ssize_t cols;
    double x0, y0, f, side, dth, tail;
    (void)self;
    Py_buffer terms;
    double level, alpha, below;
    if (!PyArg_ParseTuple(args, "y*nddd" "y*y*y*dd" "y*y*dw*" "dddw*", &fields, &cols, &x0, &y0, &f,
                          &lo, &cs, &sn, &side, &dth, &ahead, &rims, &tail, &out, &level, &alpha,
                          &below, &terms))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t n = lo.len / (3 * (Py_ssize_t)sizeof(double));
    const Py_ssize_t k = ahead.len / (Py_ssize_t)sizeof(double);
    const Py_ssize_t nodes = fields.len / (N_FIELDS * (Py_ssize_t)sizeof(double));
    if (cols <= 0 || nodes % cols != 0) {
        PyErr_SetString(PyExc_ValueError, "fields: not a whole number of grid rows");
        goto done;
    }
    if (!sized(&fields, N_FIELDS * nodes, sizeof(double), "fields") ||
        !sized(&lo, 3 * n, sizeof(double), "lo") || !sized(&cs, n, sizeof(double), "cos") ||
        !sized(&sn, n, sizeof(double), "sin") || !sized(&rims, 2 * k, sizeof(double), "rims") ||
        !sized(&out, (Py_ssize_t)N_OUT * n * k, sizeof(double), "out") ||
        !sized(&terms, n * k * SCREEN_TERMS, sizeof(float), "terms"))
        goto done;
    const Py_ssize_t rows = nodes / cols;
    float *T = terms.buf;
    const double *F = fields.buf, *L = lo.buf, *C = cs.buf, *S = sn.buf, *A = ahead.buf;
    const double *R = rims.buf;
    double *O = out.buf;
    const Py_ssize_t nk = n * k;
    int off_grid = 0;
    if (nodes > INT_MAX) {
        PyErr_SetString(PyExc_ValueError, "fields: more than 2^31 nodes");
        goto done;
    }
    /* per point of a cell: its node, and its offset from it */
    int *node = PyMem_Malloc(k * (sizeof(int) + 2 * sizeof(double)) + 1);
    if (node == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *dxs = (double *)PyMem_Malloc(2 * k * sizeof(double) + 1), *dys = dxs + k;
    if (dxs == NULL) {
        PyMem_Free(node);
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n && !off_grid; i++) {
        const double c = C[i], s = S[i];
        const double cx = L[3 * i] + side / 2, cy = L[3 * i + 1] + side / 2;
        off_grid = cell_nodes(cx, cy, c, s, A, R, k, x0, y0, f, (double)rows, (int)cols, node, dxs,
                              dys);
        if (off_grid) break;
        double *o = O + i * k;
        cell_points(F, nodes, node, dxs, dys, A, k, c, s, side, dth, tail, o, nk);
        cell_terms(o, nk, A, k, side, dth, level, alpha, below, T + i * k * SCREEN_TERMS);
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(node);
    PyMem_Free(dxs);
    if (off_grid) {
        PyErr_SetString(PyExc_IndexError, "a barrier point lies off the floor's grid");
        goto done;
    }
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&fields);
    PyBuffer_Release(&lo);
    PyBuffer_Release(&cs);
    PyBuffer_Release(&sn);
    PyBuffer_Release(&ahead);
    PyBuffer_Release(&rims);
    PyBuffer_Release(&out);
    PyBuffer_Release(&terms);
    return result;
}

/* np.minimum in single precision (NaN wins), as a select. */
static inline float sel_minf(float a, float b) {
    return a != a ? a : (b != b ? b : (a < b ? a : b));
}

/* One cell's guess of each of the u candidates (bounds._screen for one cell): over its k points
 * (terms t, 4 per point; exempt: the cell's exemptions), the least of t0 v + t1 omega + t3 spread
 * + (t2 + exempt) + lift, in single precision and in that order. */
WIDEST static void screen_cell(const float *restrict t, const float *restrict exempt, Py_ssize_t k,
                               const float *restrict v, const float *restrict om,
                               const float *restrict spread, const float *restrict lift,
                               Py_ssize_t u, float *restrict guess) {
    for (Py_ssize_t q = 0; q < u; q++) guess[q] = INFINITY;
    for (Py_ssize_t j = 0; j < k; j++) {
        const float t0 = t[SCREEN_TERMS * j], t1 = t[SCREEN_TERMS * j + 1];
        const float t3 = t[SCREEN_TERMS * j + 3];
        const float base = t[SCREEN_TERMS * j + 2] + exempt[j]; /* phi, exempted or not */
        const float *sp = spread + j * u, *lf = lift + j * u;
        for (Py_ssize_t q = 0; q < u; q++) {
            float g = t0 * v[q];
            g = g + t1 * om[q];
            g = g + t3 * sp[q];
            g = g + base;
            g = g + lf[q];
            guess[q] = sel_minf(guess[q], g);
        }
    }
}

/* The m candidates of largest guess, ties to the lower index and NaN last: what numpy's stable
 * argsort of -guess puts first (bounds._best). */
static void best_of(const float *guess, Py_ssize_t u, int64_t *best, Py_ssize_t m) {
    Py_ssize_t kept = 0;
    float value[MOST_TRIES];
    for (Py_ssize_t q = 0; q < u; q++) {
        const float g = guess[q];
        Py_ssize_t at = kept; /* after every kept guess not worse than g */
        while (at > 0 && (g == g) && (value[at - 1] != value[at - 1] || value[at - 1] < g)) at--;
        if (at >= m) continue;
        for (Py_ssize_t r = (kept < m ? kept : m - 1); r > at; r--) {
            value[r] = value[r - 1];
            best[r] = best[r - 1];
        }
        value[at] = g;
        best[at] = (int64_t)q;
        if (kept < m) kept++;
    }
}

/* screen(terms, n, rows, exempt, v, omega, spread, lift, best): for the cells rows of expand's
 * terms (n, K, 4), with their exemptions exempt (nb, K), the candidates' inputs v, omega (U,) and
 * the points' spread and lift (K, U), all float32: each cell's m best candidates into best (nb,
 * m), int64 (bounds._screen, then bounds._best). */
static PyObject *cells_screen(PyObject *self, PyObject *args) {
    Py_buffer termsb, rowsb, exemptb, vb, omb, spreadb, liftb, bestb;
    Py_ssize_t n;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*ny*y*y*y*y*y*w*", &termsb, &n, &rowsb, &exemptb, &vb, &omb,
                          &spreadb, &liftb, &bestb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t u = vb.len / (Py_ssize_t)sizeof(float);
    const Py_ssize_t nb = rowsb.len / (Py_ssize_t)sizeof(int64_t);
    const Py_ssize_t k = u ? spreadb.len / ((Py_ssize_t)sizeof(float) * u) : 0;
    const Py_ssize_t m = nb ? bestb.len / ((Py_ssize_t)sizeof(int64_t) * nb) : 0;
    if (!sized(&termsb, n * k * SCREEN_TERMS, sizeof(float), "terms") ||
        !sized(&exemptb, nb * k, sizeof(float), "exempt") ||
        !sized(&omb, u, sizeof(float), "omega") || !sized(&liftb, k * u, sizeof(float), "lift") ||
        !sized(&bestb, nb * m, sizeof(int64_t), "best"))
        goto done;
    if (nb && (m < 1 || m > MOST_TRIES || m > u)) {
        PyErr_Format(PyExc_ValueError, "best: 1 to %d candidates, at most the %zd given",
                     MOST_TRIES, u);
        goto done;
    }
    const int64_t *RW = rowsb.buf;
    for (Py_ssize_t b = 0; b < nb; b++)
        if (RW[b] < 0 || RW[b] >= n) {
            PyErr_SetString(PyExc_IndexError, "rows out of range");
            goto done;
        }
    float *guess = PyMem_Malloc(u * sizeof(float) + 1);
    if (guess == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const float *T = termsb.buf, *E = exemptb.buf, *V = vb.buf, *OM = omb.buf;
    const float *SP = spreadb.buf, *LF = liftb.buf;
    int64_t *BEST = bestb.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < nb; b++) {
        screen_cell(T + RW[b] * k * SCREEN_TERMS, E + b * k, k, V, OM, SP, LF, u, guess);
        best_of(guess, u, BEST + b * m, m);
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(guess);
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&termsb);
    PyBuffer_Release(&rowsb);
    PyBuffer_Release(&exemptb);
    PyBuffer_Release(&vb);
    PyBuffer_Release(&omb);
    PyBuffer_Release(&spreadb);
    PyBuffer_Release(&liftb);
    PyBuffer_Release(&bestb);
    return result;
}

/* One row's lower bound over a cell and its centre value, for one gain al (bounds.
 * _linear_row_bounds at one point; the point's fields as named there). */
static inline void linear_row(double al, double v, double om, double ell, double level,
                              double half, double r_th, double hc, double ge, double gp,
                              double gx, double gy, double hep, double hpp, double hex,
                              double hey, double hpx, double hpy, double eh, double eg, double mm,
                              double g, double hlo, double rho, double du, double e1,
                              double slope, double *bound, double *value) {
    const double val = v * ge + om * (ell * gp) + al * (hc - level);
    const double ddx = v * hex + om * (ell * hpx) + al * gx;
    const double ddy = v * hey + om * (ell * hpy) + al * gy;
    const double ddt = v * (ell * hep + gp) + om * (ell * ell * hpp - ell * ge) + al * ell * gp;
    const double e0 = al * (eh + 2 * half * eg + ell * eg * r_th +
                            (mm * (rho * rho) + g * ell * (r_th * r_th)) / 2);
    double bd = val - half * (fabs(ddx) + fabs(ddy));
    bd -= r_th * fabs(ddt);
    bd -= e1 * du;
    bd -= e0;
    double first = val + al * (hlo - hc);
    first -= slope * du;
    *bound = sel_max(bd, first);
    *value = val;
}

/* One input's rows (v, om) at one cell's k points (X: its first point of field 0, fields nk
 * apart; hl: h's lower bounds there): each row's lower bound over the cell into bound, its
 * centre value into value, both lifted by the exemptions (bi: the input's column of by_input,
 * rows u apart; bc: the cell's by_cell). Mode as in bounded; `two` says mode 2, a constant in
 * each of the loops it is inlined in, so both vectorise. */
static inline void input_rows_of(const double *restrict X, Py_ssize_t nk, Py_ssize_t k,
                                 const double *restrict A, const double *restrict hl, double v,
                                 double om, int mode, const int two, double level, double alpha,
                                 double recovery, double side, double dth,
                                 const float *restrict bi, Py_ssize_t u,
                                 const float *restrict bc, double *restrict bound,
                                 double *restrict value) {
    const double half = side / 2, r_xy = side / sqrt(2.0), r_th = dth / 2;
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC ivdep
#endif
    for (Py_ssize_t j = 0; j < k; j++) {
        const double ell = A[j];
        const double hc = X[HC * nk + j], ge = X[GE * nk + j], gp = X[GP * nk + j];
        const double gx = X[GX * nk + j], gy = X[GY * nk + j];
        const double hep = X[HEP * nk + j], hpp = X[HPP * nk + j];
        const double hex = X[HEX * nk + j], hey = X[HEY * nk + j];
        const double hpx = X[HPX * nk + j], hpy = X[HPY * nk + j];
        const double eh = X[EH * nk + j], eg = X[EG * nk + j], eH = X[EHH * nk + j];
        const double mm = X[MM * nk + j], tt = X[TT * nk + j], g = X[GG * nk + j];
        const double hlo = hl[j];
        const double rho = side / sqrt(2.0) + ell * dth / 2;
        const double du = sqrt(ell * ell * (om * om) + v * v);
        const double e1 = eg + 2 * half * eH + (ell * eH + eg) * r_th +
                          (tt * (rho * rho) + 2 * mm * r_xy * r_th +
                           (3 * mm * ell + g) * (r_th * r_th)) /
                              2;
        const double slope = eg + mm * rho + (sqrt(gx * gx + gy * gy) + eg) * r_th;
        /* the gain of the first (or only) piece: alpha, or in mode 1 the centre's side's */
        const double al = mode == 1 ? (hc >= level ? alpha : recovery) : alpha;
        double bd, val;
        linear_row(al, v, om, ell, level, half, r_th, hc, ge, gp, gx, gy, hep, hpp, hex, hey, hpx,
                   hpy, eh, eg, mm, g, hlo, rho, du, e1, slope, &bd, &val);
        if (two) { /* the smaller of the two gains' bounds */
            double bd2, val2;
            linear_row(recovery, v, om, ell, level, half, r_th, hc, ge, gp, gx, gy, hep, hpp, hex,
                       hey, hpx, hpy, eh, eg, mm, g, hlo, rho, du, e1, slope, &bd2, &val2);
            bd = sel_min(bd, bd2);
            val = sel_min(val, val2);
        }
        const double free = (double)(bi[j * u] + bc[j]);
        bound[j] = bd + free;
        value[j] = val + free;
    }
}

WIDEST static void input_rows(const double *restrict X, Py_ssize_t nk, Py_ssize_t k,
                              const double *restrict A, const double *restrict hl, double v,
                              double om, int mode, double level, double alpha, double recovery,
                              double side, double dth, const float *restrict bi, Py_ssize_t u,
                              const float *restrict bc, double *restrict bound,
                              double *restrict value) {
    if (mode == 2)
        input_rows_of(X, nk, k, A, hl, v, om, mode, 1, level, alpha, recovery, side, dth, bi, u,
                      bc, bound, value);
    else
        input_rows_of(X, nk, k, A, hl, v, om, mode, 0, level, alpha, recovery, side, dth, bi, u,
                      bc, bound, value);
}

/* One cell's tried inputs (tries, m of them): whether some input's row bounds are >= 0 at
 * every point (ok), and whether some input's rows at the centre are (near). X, nk, hl, bc: the
 * cell's, as input_rows reads them; lifted: room for 2 k doubles. */
static void tried_inputs(const double *restrict X, Py_ssize_t nk, Py_ssize_t k,
                         const double *restrict A, const double *restrict hl,
                         const int64_t *restrict tries, Py_ssize_t m, const double *restrict U,
                         int mode, double level, double alpha, double recovery, double side,
                         double dth, const float *restrict bi, Py_ssize_t u,
                         const float *restrict bc, double *restrict lifted,
                         unsigned char *ok, unsigned char *near) {
    unsigned char any_ok = 0, any_near = 0;
    for (Py_ssize_t t = 0; t < m && !(any_ok && any_near); t++) {
        const Py_ssize_t cand = (Py_ssize_t)tries[t];
        input_rows(X, nk, k, A, hl, U[2 * cand], U[2 * cand + 1], mode, level, alpha, recovery,
                   side, dth, bi + cand, u, bc, lifted, lifted + k);
        int all_ok = 1, all_near = 1;
        for (Py_ssize_t j = 0; j < k; j++) {
            all_ok &= lifted[j] >= 0;
            all_near &= lifted[k + j] >= 0;
        }
        any_ok |= (unsigned char)all_ok;
        any_near |= (unsigned char)all_near;
    }
    *ok = any_ok;
    *near = any_near;
}

/* bounded(cells, n, rows, hlo, tries, candidates, by_input, by_cell, ahead, level, alpha,
 * recovery, mode, side, dth, ok, near): for each band cell b (rows[b] its row of cells), whether
 * some tried input's row bounds are >= 0 at every point (ok[b]), and whether some tried input's
 * rows at the centre are (near[b]). mode: 0 one gain (alpha), 1 the gain of the centre's side of
 * the level, 2 the smaller of the two gains' bounds. */
static PyObject *cells_bounded(PyObject *self, PyObject *args) {
    Py_buffer cells, rowsb, hlob, triesb, candb, byib, bycb, aheadb, okb, nearb;
    Py_ssize_t n;
    double level, alpha, recovery, side, dth;
    int mode;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*ny*y*y*y*y*y*y*dddiddw*w*", &cells, &n, &rowsb, &hlob,
                          &triesb, &candb, &byib, &bycb, &aheadb, &level, &alpha, &recovery,
                          &mode, &side, &dth, &okb, &nearb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t k = aheadb.len / (Py_ssize_t)sizeof(double);
    const Py_ssize_t nb = rowsb.len / (Py_ssize_t)sizeof(int64_t);
    const Py_ssize_t m = nb ? triesb.len / ((Py_ssize_t)sizeof(int64_t) * nb) : 0;
    const Py_ssize_t u = candb.len / (2 * (Py_ssize_t)sizeof(double));
    if (!sized(&cells, (Py_ssize_t)N_OUT * n * k, sizeof(double), "cells") ||
        !sized(&hlob, nb * k, sizeof(double), "hlo") ||
        !sized(&triesb, nb * m, sizeof(int64_t), "tries") ||
        !sized(&byib, k * u, sizeof(float), "by_input") ||
        !sized(&bycb, nb * k, sizeof(float), "by_cell") || !sized(&okb, nb, 1, "ok") ||
        !sized(&nearb, nb, 1, "near"))
        goto done;
    if (mode < 0 || mode > 2) {
        PyErr_SetString(PyExc_ValueError, "mode: 0, 1 or 2");
        goto done;
    }
    const double *X = cells.buf, *HL = hlob.buf, *U = candb.buf, *A = aheadb.buf;
    const int64_t *RW = rowsb.buf, *TR = triesb.buf;
    const float *BI = byib.buf, *BC = bycb.buf;
    unsigned char *OK = okb.buf, *NEAR = nearb.buf;
    int bad_index = 0;
    for (Py_ssize_t b = 0; b < nb; b++) {
        if (RW[b] < 0 || RW[b] >= n) bad_index = 1;
        for (Py_ssize_t t = 0; t < m; t++)
            if (TR[b * m + t] < 0 || TR[b * m + t] >= u) bad_index = 1;
    }
    if (bad_index) {
        PyErr_SetString(PyExc_IndexError, "rows or tries out of range");
        goto done;
    }
    const Py_ssize_t nk = n * k;
    double *lifted = PyMem_Malloc(2 * k * sizeof(double) + 1); /* one input's rows: bound, value */
    if (lifted == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < nb; b++) {
        const Py_ssize_t i = (Py_ssize_t)RW[b];
        tried_inputs(X + i * k, nk, k, A, HL + b * k, TR + b * m, m, U, mode, level, alpha,
                     recovery, side, dth, BI, u, BC + b * k, lifted, OK + b, NEAR + b);
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(lifted);
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&cells);
    PyBuffer_Release(&rowsb);
    PyBuffer_Release(&hlob);
    PyBuffer_Release(&triesb);
    PyBuffer_Release(&candb);
    PyBuffer_Release(&byib);
    PyBuffer_Release(&bycb);
    PyBuffer_Release(&aheadb);
    PyBuffer_Release(&okb);
    PyBuffer_Release(&nearb);
    return result;
}

enum { MOST_ROWS = 8 }; /* the most rows a violation is sought with (classify.VIOLATION_ROWS) */

/* rows.feasible_rows for one state: whether some u of the box meets c_r . u >= d_r for each of
 * the n rows. Exact: a non-empty polygon has a vertex where two lines (box edges or rows) cross,
 * so some such crossing, inside the box, meets every row (to feasible_rows' tolerances). */
static int feasible(const double (*c)[2], const double *d, int n, const double *lo,
                    const double *hi) {
    double pts[4 + 4 * MOST_ROWS + MOST_ROWS * (MOST_ROWS - 1) / 2][2];
    int np_ = 0;
    for (int a = 0; a < 2; a++)
        for (int b = 0; b < 2; b++) {
            pts[np_][0] = a ? hi[0] : lo[0];
            pts[np_][1] = b ? hi[1] : lo[1];
            np_++;
        }
    for (int axis = 0; axis < 2; axis++)
        for (int end = 0; end < 2; end++) {
            const double bound = end ? hi[axis] : lo[axis];
            for (int r = 0; r < n; r++) {
                pts[np_][axis] = bound;
                pts[np_][1 - axis] = (d[r] - c[r][axis] * bound) / c[r][1 - axis];
                np_++;
            }
        }
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) {
            const double det = c[i][0] * c[j][1] - c[i][1] * c[j][0];
            pts[np_][0] = (d[i] * c[j][1] - d[j] * c[i][1]) / det;
            pts[np_][1] = (c[i][0] * d[j] - c[j][0] * d[i]) / det;
            np_++;
        }
    const double span0 = fabs(hi[0] - lo[0]) * 1e-9 + 1e-12;
    const double span1 = fabs(hi[1] - lo[1]) * 1e-9 + 1e-12;
    for (int q = 0; q < np_; q++) {
        const double u0 = pts[q][0], u1 = pts[q][1];
        if (!(isfinite(u0) && isfinite(u1))) continue;
        if (!(u0 >= lo[0] - span0 && u0 <= hi[0] + span0 && u1 >= lo[1] - span1 &&
              u1 <= hi[1] + span1))
            continue;
        const double v0 = fmin(fmax(u0, lo[0]), hi[0]), v1 = fmin(fmax(u1, lo[1]), hi[1]);
        int meets = 1;
        for (int r = 0; r < n && meets; r++)
            meets = v0 * c[r][0] + v1 * c[r][1] - d[r] >= -(1e-9 * (1.0 + fabs(d[r])));
        if (meets) return 1;
    }
    return 0;
}

/* classify._violated at one cell (X: its first point of field 0, fields nk apart; c, s: its
 * centre's heading): 1 where its centre is provably in S and no input of the box meets its `most`
 * tightest rows, each relaxed by its Taylor error. */
static int violated_cell(const double *restrict X, Py_ssize_t nk, Py_ssize_t k, double c,
                         double s, const double *restrict A, const double *restrict R,
                         const unsigned char *restrict LEARNED, const unsigned char *restrict REAR,
                         const double *restrict LO, const double *restrict HI,
                         const double *restrict U, Py_ssize_t u, double level, double alpha,
                         double recovery, int most) {
    const double reach0 = fmax(fabs(LO[0]), fabs(HI[0])), reach1 = fmax(fabs(LO[1]), fabs(HI[1]));
    int in_s = 1, count = 0;
    double sc[MOST_ROWS][2], sd[MOST_ROWS], slack[MOST_ROWS];
    for (Py_ssize_t j = 0; j < k; j++) {
        const double hc = X[HC * nk + j], eh = X[EH * nk + j], eg = X[EG * nk + j];
        const double ge = X[GE * nk + j], c1 = A[j] * X[GP * nk + j];
        if (LEARNED[j] && !(hc - eh >= level)) in_s = 0;
        const double s_ = hc + eh - level;
        const double phi = s_ >= 0 ? alpha * s_ : recovery * s_;
        const double d = -phi - eg * (reach0 + A[j] * reach1) - 1e-7;
        const double behind = R[2 * j] * c + R[2 * j + 1] * s;
        const int used = !REAR[j] || (behind < -1e-9 && ge > eg);
        const double worst = fmin(ge * LO[0], ge * HI[0]) + fmin(c1 * LO[1], c1 * HI[1]);
        if (!(used && worst < d)) continue;
        /* keep the `most` of least slack (ties: the earlier row), sorted */
        const double sl = worst - d;
        int at_ = count;
        while (at_ > 0 && slack[at_ - 1] > sl) at_--;
        if (at_ >= most) continue;
        const int last = count < most ? count : most - 1;
        for (int q = last; q > at_; q--) {
            slack[q] = slack[q - 1];
            sd[q] = sd[q - 1];
            sc[q][0] = sc[q - 1][0];
            sc[q][1] = sc[q - 1][1];
        }
        slack[at_] = sl;
        sd[at_] = d;
        sc[at_][0] = ge;
        sc[at_][1] = c1;
        if (count < most) count++;
    }
    int bad = 0;
    if (in_s && count > 0) {
        int shown = 0; /* a candidate meeting every row: feasible, no exact test needed */
        for (Py_ssize_t q = 0; q < u && !shown; q++) {
            int meets = 1;
            for (int r = 0; r < count && meets; r++)
                meets = sc[r][0] * U[2 * q] + sc[r][1] * U[2 * q + 1] - sd[r] >= 0.0;
            shown = meets;
        }
        bad = !shown && !feasible((const double (*)[2])sc, sd, count, LO, HI);
    }
    return bad;
}

/* violated(cells, n, rows, cos, sin, ahead, rims, learned, rear, u_min, u_max, candidates, level,
 * alpha, recovery, most, out): classify._violated at the cells rows of cells (their centre states'
 * heading cos, sin): out[b] = 1 where the centre is provably in S and no input of the box meets
 * its rows, each relaxed by its Taylor error (a rear row whose use is in doubt dropped), of which
 * the `most` (<= MOST_ROWS) tightest (a relaxation: fewer rows, still infeasible, is a proof). */
static PyObject *cells_violated(PyObject *self, PyObject *args) {
    Py_buffer cells, rowsb, cb, sb, aheadb, rimsb, learnedb, rearb, ulob, uhib, candb, outb;
    Py_ssize_t n;
    double level, alpha, recovery;
    int most;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*ny*y*y*y*y*y*y*y*y*y*dddiw*", &cells, &n, &rowsb, &cb, &sb,
                          &aheadb, &rimsb, &learnedb, &rearb, &ulob, &uhib, &candb, &level,
                          &alpha, &recovery, &most, &outb))
        return NULL;
    PyObject *result = NULL;
    if (most < 1 || most > MOST_ROWS) {
        PyErr_Format(PyExc_ValueError, "most: 1 to %d rows", MOST_ROWS);
        goto done;
    }
    const Py_ssize_t k = aheadb.len / (Py_ssize_t)sizeof(double);
    const Py_ssize_t nb = rowsb.len / (Py_ssize_t)sizeof(int64_t);
    const Py_ssize_t u = candb.len / (2 * (Py_ssize_t)sizeof(double));
    if (!sized(&cells, (Py_ssize_t)N_OUT * n * k, sizeof(double), "cells") ||
        !sized(&cb, nb, sizeof(double), "cos") || !sized(&sb, nb, sizeof(double), "sin") ||
        !sized(&rimsb, 2 * k, sizeof(double), "rims") || !sized(&learnedb, k, 1, "learned") ||
        !sized(&rearb, k, 1, "rear") || !sized(&ulob, 2, sizeof(double), "u_min") ||
        !sized(&uhib, 2, sizeof(double), "u_max") || !sized(&outb, nb, 1, "out"))
        goto done;
    const int64_t *RW = rowsb.buf;
    for (Py_ssize_t b = 0; b < nb; b++)
        if (RW[b] < 0 || RW[b] >= n) {
            PyErr_SetString(PyExc_IndexError, "rows out of range");
            goto done;
        }
    const double *X = cells.buf, *C = cb.buf, *S = sb.buf, *A = aheadb.buf, *R = rimsb.buf;
    const double *LO = ulob.buf, *HI = uhib.buf, *U = candb.buf;
    const unsigned char *LEARNED = learnedb.buf, *REAR = rearb.buf;
    unsigned char *OUT = outb.buf;
    const Py_ssize_t nk = n * k;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < nb; b++)
        OUT[b] = (unsigned char)violated_cell(X + RW[b] * k, nk, k, C[b], S[b], A, R, LEARNED,
                                              REAR, LO, HI, U, u, level, alpha, recovery, most);
    Py_END_ALLOW_THREADS
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&cells);
    PyBuffer_Release(&rowsb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&aheadb);
    PyBuffer_Release(&rimsb);
    PyBuffer_Release(&learnedb);
    PyBuffer_Release(&rearb);
    PyBuffer_Release(&ulob);
    PyBuffer_Release(&uhib);
    PyBuffer_Release(&candb);
    PyBuffer_Release(&outb);
    return result;
}

/* feasible_rows(c, d, used, u_min, u_max, out): rows.feasible_rows for n states of k <= MOST_ROWS
 * rows each (c (n, k, 2), d and used (n, k)), as the violation search tests them. */
static PyObject *cells_feasible_rows(PyObject *self, PyObject *args) {
    Py_buffer cb, db, usedb, ulob, uhib, outb;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*w*", &cb, &db, &usedb, &ulob, &uhib, &outb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t n = outb.len, k = n ? db.len / ((Py_ssize_t)sizeof(double) * n) : 0;
    if (!sized(&cb, 2 * n * k, sizeof(double), "c") || !sized(&db, n * k, sizeof(double), "d") ||
        !sized(&usedb, n * k, 1, "used") || !sized(&ulob, 2, sizeof(double), "u_min") ||
        !sized(&uhib, 2, sizeof(double), "u_max"))
        goto done;
    if (k > MOST_ROWS) {
        PyErr_Format(PyExc_ValueError, "at most %d rows per state", MOST_ROWS);
        goto done;
    }
    const double *C = cb.buf, *D = db.buf;
    const unsigned char *USED = usedb.buf;
    unsigned char *OUT = outb.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        double c[MOST_ROWS][2], d[MOST_ROWS];
        int m = 0;
        for (Py_ssize_t r = 0; r < k; r++)
            if (USED[i * k + r]) {
                c[m][0] = C[2 * (i * k + r)];
                c[m][1] = C[2 * (i * k + r) + 1];
                d[m] = D[i * k + r];
                m++;
            }
        OUT[i] = (unsigned char)feasible((const double (*)[2])c, d, m, ulob.buf, uhib.buf);
    }
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&cb);
    PyBuffer_Release(&db);
    PyBuffer_Release(&usedb);
    PyBuffer_Release(&ulob);
    PyBuffer_Release(&uhib);
    PyBuffer_Release(&outb);
    return result;
}

/* One cell's range of h (lo, hi at its k points) narrowed by its row t of the squares' bounds
 * (which takes the narrowed bounds): 1 outside, 2 stopping serves, else 0 (tighten's verdict). */
static int tighten_cell(double *restrict lo, double *restrict hi, double *restrict t,
                        const unsigned char *restrict LEARNED, Py_ssize_t k, double level) {
    int outside = 0, stop = 1;
    for (Py_ssize_t j = 0; j < k; j++) {
        if (LEARNED[j]) {
            hi[j] = sel_min(hi[j], t[j]);
            t[j] = hi[j];
            outside |= hi[j] < level;
        } else {
            lo[j] = sel_max(lo[j], t[j]);
            t[j] = lo[j];
            stop &= lo[j] >= level;
        }
    }
    return outside ? 1 : stop ? 2 : 0;
}

/* tighten(cells, n, tight, rest, learned, level, verdict): classify._classify's use of the
 * squares' bounds: h's range at each point of cell i (cells' HLO, HHI, updated in place) narrowed
 * by the row rest[i] of tight (N, K): the upper bound at a learned point, the lower elsewhere;
 * that row then set to the narrowed bound it holds. verdict[i]: 1 outside (some learned point's
 * h below the level over the whole cell), 2 stopping serves (every other point's h at least the
 * level), else 0 (the band). */
static PyObject *cells_tighten(PyObject *self, PyObject *args) {
    Py_buffer cells, tightb, restb, learnedb, verdictb;
    Py_ssize_t n;
    double level;
    (void)self;
    if (!PyArg_ParseTuple(args, "w*nw*y*y*dw*", &cells, &n, &tightb, &restb, &learnedb, &level,
                          &verdictb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t k = learnedb.len;
    const Py_ssize_t rows = k ? tightb.len / ((Py_ssize_t)sizeof(double) * k) : 0;
    if (!sized(&cells, (Py_ssize_t)N_OUT * n * k, sizeof(double), "cells") ||
        !sized(&tightb, rows * k, sizeof(double), "tight") ||
        !sized(&restb, n, sizeof(int64_t), "rest") || !sized(&verdictb, n, 1, "verdict"))
        goto done;
    const int64_t *RS = restb.buf;
    for (Py_ssize_t i = 0; i < n; i++)
        if (RS[i] < 0 || RS[i] >= rows) {
            PyErr_SetString(PyExc_IndexError, "rest out of range");
            goto done;
        }
    double *X = cells.buf, *TI = tightb.buf;
    const unsigned char *LEARNED = learnedb.buf;
    unsigned char *V = verdictb.buf;
    const Py_ssize_t nk = n * k;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++)
        V[i] = (unsigned char)tighten_cell(X + HLO * nk + i * k, X + HHI * nk + i * k, TI + RS[i] * k,
                                           LEARNED, k, level);
    Py_END_ALLOW_THREADS
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&cells);
    PyBuffer_Release(&tightb);
    PyBuffer_Release(&restb);
    PyBuffer_Release(&learnedb);
    PyBuffer_Release(&verdictb);
    return result;
}

/* floor._Floor.index: the square holding coordinate x of an axis starting at o, rounded outward
 * by `out` (-1 down, +1 up). */
static inline double square_of(double x, double o, double f, double out) {
    return floor((x - o) / f + (0.5 + out * 1e-7));
}

/* starts(lo, cmin, cmax, smin, smax, side, ahead, rims, x0, y0, f, rows, cols, a0, b0, wa, wb):
 * floor._square_range's windows for the cells lo (n, 3) of one heading sector (cmin ... smax:
 * the range of each cell's heading's cosine and sine): each point's box [lo + ahead (cmin, smin)
 * + rim, lo + side + ahead (cmax, smax) + rim], as the first square it touches (a0, b0: (n, K),
 * int64) and the most squares any cell's box spans, per point (wa, wb: (K,)). The same
 * operations as numpy's, in its order. Raises IndexError for a box starting off the floor. */
static PyObject *cells_starts(PyObject *self, PyObject *args) {
    Py_buffer lob, cminb, cmaxb, sminb, smaxb, aheadb, rimsb, a0b, b0b, wab, wbb;
    double side, x0, y0, f;
    Py_ssize_t rows, cols;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*dy*y*dddnnw*w*w*w*", &lob, &cminb, &cmaxb, &sminb,
                          &smaxb, &side, &aheadb, &rimsb, &x0, &y0, &f, &rows, &cols, &a0b, &b0b,
                          &wab, &wbb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t n = lob.len / (3 * (Py_ssize_t)sizeof(double));
    const Py_ssize_t k = aheadb.len / (Py_ssize_t)sizeof(double);
    if (!sized(&cminb, n, sizeof(double), "cmin") || !sized(&cmaxb, n, sizeof(double), "cmax") ||
        !sized(&sminb, n, sizeof(double), "smin") || !sized(&smaxb, n, sizeof(double), "smax") ||
        !sized(&rimsb, 2 * k, sizeof(double), "rims") ||
        !sized(&a0b, n * k, sizeof(int64_t), "a0") || !sized(&b0b, n * k, sizeof(int64_t), "b0") ||
        !sized(&wab, k, sizeof(int64_t), "wa") || !sized(&wbb, k, sizeof(int64_t), "wb"))
        goto done;
    const double *L = lob.buf, *CMIN = cminb.buf, *CMAX = cmaxb.buf, *SMIN = sminb.buf;
    const double *SMAX = smaxb.buf, *A = aheadb.buf, *R = rimsb.buf;
    int64_t *A0 = a0b.buf, *B0 = b0b.buf, *WA = wab.buf, *WB = wbb.buf;
    int off = 0;
    for (Py_ssize_t j = 0; j < k; j++) WA[j] = WB[j] = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j < k; j++) {
            const double x = L[3 * i], y = L[3 * i + 1];
            const double a = square_of(x + A[j] * CMIN[i] + R[2 * j], x0, f, -1);
            const double b = square_of(y + A[j] * SMIN[i] + R[2 * j + 1], y0, f, -1);
            const double a1 = square_of(x + side + A[j] * CMAX[i] + R[2 * j], x0, f, 1);
            const double b1 = square_of(y + side + A[j] * SMAX[i] + R[2 * j + 1], y0, f, 1);
            off |= !(a >= 0 && a < (double)rows && b >= 0 && b < (double)cols);
            A0[i * k + j] = (int64_t)a;
            B0[i * k + j] = (int64_t)b;
            const int64_t da = (int64_t)a1 - (int64_t)a, db = (int64_t)b1 - (int64_t)b;
            WA[j] = da > WA[j] ? da : WA[j];
            WB[j] = db > WB[j] ? db : WB[j];
        }
    Py_END_ALLOW_THREADS
    if (off) {
        PyErr_SetString(PyExc_IndexError, "a window starts off the floor");
        goto done;
    }
    for (Py_ssize_t j = 0; j < k && n; j++) {
        WA[j] += 1;
        WB[j] += 1;
    }
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&lob);
    PyBuffer_Release(&cminb);
    PyBuffer_Release(&cmaxb);
    PyBuffer_Release(&sminb);
    PyBuffer_Release(&smaxb);
    PyBuffer_Release(&aheadb);
    PyBuffer_Release(&rimsb);
    PyBuffer_Release(&a0b);
    PyBuffer_Release(&b0b);
    PyBuffer_Release(&wab);
    PyBuffer_Release(&wbb);
    return result;
}

/* windows(hlo, hhi, rows, a0, b0, wa, wb, learned, out): floor._square_range's reading of the
 * floor's squares: for each cell i and point k, over the squares [a0, a0 + wa[k]) x [b0, b0 +
 * wb[k]) (a0 = a0[i, k], b0 likewise; past the floor's last row or column its edge, as
 * scipy.ndimage's "nearest" mode repeats it), the largest hhi at a learned point, else the least
 * hlo, into out[i, k]. hlo, hhi: (rows, cols), float64. Exact (extremes round nothing), so the
 * same values as the running extremes floor._running computes for the whole floor, without them. */
static PyObject *cells_windows(PyObject *self, PyObject *args) {
    Py_buffer hlob, hhib, a0b, b0b, wab, wbb, learnedb, outb;
    Py_ssize_t rows;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*ny*y*y*y*y*w*", &hlob, &hhib, &rows, &a0b, &b0b, &wab, &wbb,
                          &learnedb, &outb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t k = learnedb.len;
    const Py_ssize_t nodes = hlob.len / (Py_ssize_t)sizeof(double);
    const Py_ssize_t n = k ? a0b.len / ((Py_ssize_t)sizeof(int64_t) * k) : 0;
    if (rows <= 0 || nodes % rows != 0) {
        PyErr_SetString(PyExc_ValueError, "hlo: not a whole number of rows");
        goto done;
    }
    const Py_ssize_t cols = nodes / rows;
    if (!sized(&hhib, nodes, sizeof(double), "hhi") ||
        !sized(&a0b, n * k, sizeof(int64_t), "a0") || !sized(&b0b, n * k, sizeof(int64_t), "b0") ||
        !sized(&wab, k, sizeof(int64_t), "wa") || !sized(&wbb, k, sizeof(int64_t), "wb") ||
        !sized(&outb, n * k, sizeof(double), "out"))
        goto done;
    const int64_t *A0 = a0b.buf, *B0 = b0b.buf, *WA = wab.buf, *WB = wbb.buf;
    for (Py_ssize_t j = 0; j < k; j++)
        if (WA[j] < 1 || WB[j] < 1) {
            PyErr_SetString(PyExc_ValueError, "windows: at least one square a side");
            goto done;
        }
    for (Py_ssize_t q = 0; q < n * k; q++)
        if (A0[q] < 0 || A0[q] >= rows || B0[q] < 0 || B0[q] >= cols) {
            PyErr_SetString(PyExc_IndexError, "a window starts off the floor");
            goto done;
        }
    const double *LO = hlob.buf, *HI = hhib.buf;
    const unsigned char *LEARNED = learnedb.buf;
    double *OUT = outb.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j < k; j++) {
            const Py_ssize_t a = A0[i * k + j], b = B0[i * k + j];
            const Py_ssize_t a1 = a + WA[j] < rows ? a + WA[j] : rows;
            const Py_ssize_t b1 = b + WB[j] < cols ? b + WB[j] : cols;
            double best;
            if (LEARNED[j]) {
                best = -INFINITY;
                for (Py_ssize_t r = a; r < a1; r++)
                    for (Py_ssize_t c = b; c < b1; c++)
                        best = HI[r * cols + c] > best ? HI[r * cols + c] : best;
            } else {
                best = INFINITY;
                for (Py_ssize_t r = a; r < a1; r++)
                    for (Py_ssize_t c = b; c < b1; c++)
                        best = LO[r * cols + c] < best ? LO[r * cols + c] : best;
            }
            OUT[i * k + j] = best;
        }
    Py_END_ALLOW_THREADS
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&hlob);
    PyBuffer_Release(&hhib);
    PyBuffer_Release(&a0b);
    PyBuffer_Release(&b0b);
    PyBuffer_Release(&wab);
    PyBuffer_Release(&wbb);
    PyBuffer_Release(&learnedb);
    PyBuffer_Release(&outb);
    return result;
}

/* The statuses classify writes: casl.verification.config's CERTIFIED ... OUTSIDE, in its order
 * (compiled.py maps them through its own names). */
enum { S_CERTIFIED, S_VIOLATED, S_UNKNOWN, S_OUTSIDE };

/* classify(fields, cols, x0, y0, f, lo, cos, sin, side, dth, ahead, rims, learned, rear, tail,
 * level, alpha, recovery, mode, tight, rest, candidates, u_min, u_max, v, omega, spread,
 * by_input, by_cell, best, screen, most, status): classify._classify's cells past the squares'
 * bounds, each from start to end while its data stays in the cache: expand, tighten (tight's row
 * rest[i] narrowed), then for the band the screen (screen = 1: best[i] written; 0: read), the
 * tried inputs' bounds (bounded) and, where no tried input's rows hold even at the centre, the
 * violation search (violated). status[i]: S_CERTIFIED ... S_OUTSIDE. The same functions as the
 * separate steps, on one cell's data at a time. Raises IndexError for a point off the floor. */
static PyObject *cells_classify(PyObject *self, PyObject *args) {
    Py_buffer fields, lob, cb, sb, aheadb, rimsb, learnedb, rearb, tightb, restb, candb, ulob, uhib;
    Py_buffer vb, omb, spreadb, byib, bycb, bestb, statusb;
    Py_ssize_t cols;
    double x0, y0, f, side, dth, tail, level, alpha, recovery;
    int mode, screen, most;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nddd" "y*y*y*dd" "y*y*y*y*d" "dddi" "w*y*" "y*y*y*"
                          "y*y*y*y*y*w*ii" "w*", &fields, &cols, &x0, &y0, &f, &lob, &cb, &sb,
                          &side, &dth, &aheadb, &rimsb, &learnedb, &rearb, &tail, &level, &alpha,
                          &recovery, &mode, &tightb, &restb, &candb, &ulob, &uhib, &vb, &omb,
                          &spreadb, &byib, &bycb, &bestb, &screen, &most, &statusb))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t n = lob.len / (3 * (Py_ssize_t)sizeof(double));
    const Py_ssize_t k = aheadb.len / (Py_ssize_t)sizeof(double);
    const Py_ssize_t u = candb.len / (2 * (Py_ssize_t)sizeof(double));
    const Py_ssize_t nodes = fields.len / (N_FIELDS * (Py_ssize_t)sizeof(double));
    const Py_ssize_t rows = k ? tightb.len / ((Py_ssize_t)sizeof(double) * k) : 0;
    const Py_ssize_t m = n ? bestb.len / ((Py_ssize_t)sizeof(int64_t) * n) : 0;
    if (cols <= 0 || nodes % cols != 0 || nodes > INT_MAX) {
        PyErr_SetString(PyExc_ValueError, "fields: not a whole number of grid rows, < 2^31 nodes");
        goto done;
    }
    if (!sized(&fields, N_FIELDS * nodes, sizeof(double), "fields") ||
        !sized(&cb, n, sizeof(double), "cos") || !sized(&sb, n, sizeof(double), "sin") ||
        !sized(&rimsb, 2 * k, sizeof(double), "rims") || !sized(&learnedb, k, 1, "learned") ||
        !sized(&rearb, k, 1, "rear") || !sized(&tightb, rows * k, sizeof(double), "tight") ||
        !sized(&restb, n, sizeof(int64_t), "rest") ||
        !sized(&ulob, 2, sizeof(double), "u_min") || !sized(&uhib, 2, sizeof(double), "u_max") ||
        !sized(&vb, u, sizeof(float), "v") || !sized(&omb, u, sizeof(float), "omega") ||
        !sized(&spreadb, k * u, sizeof(float), "spread") ||
        !sized(&byib, k * u, sizeof(float), "by_input") ||
        !sized(&bycb, n * k, sizeof(float), "by_cell") ||
        !sized(&bestb, n * m, sizeof(int64_t), "best") || !sized(&statusb, n, 1, "status"))
        goto done;
    if (mode < 0 || mode > 2 || most < 1 || most > MOST_ROWS ||
        (n && (m < 1 || m > MOST_TRIES || m > u))) {
        PyErr_Format(PyExc_ValueError, "mode 0 to 2, most 1 to %d rows, 1 to %d tries of %zd",
                     MOST_ROWS, MOST_TRIES, u);
        goto done;
    }
    const int64_t *RS = restb.buf;
    int64_t *BEST = bestb.buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        int bad = RS[i] < 0 || RS[i] >= rows;
        for (Py_ssize_t t = 0; t < m && !screen; t++) bad |= BEST[i * m + t] < 0 || BEST[i * m + t] >= u;
        if (bad) {
            PyErr_SetString(PyExc_IndexError, "rest or best out of range");
            goto done;
        }
    }
    /* one cell's scratch: its Taylor data (N_OUT fields of k points), its points' nodes and
     * offsets, its screen's terms and guesses, one input's rows */
    const size_t doubles = (size_t)(N_OUT * k + 2 * k + 2 * k), floats = (size_t)(k * SCREEN_TERMS + u);
    double *O = PyMem_Malloc(doubles * sizeof(double) + floats * sizeof(float) + k * sizeof(int) + 1);
    if (O == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *dxs = O + N_OUT * k, *dys = dxs + k, *lifted = dys + k;
    float *terms = (float *)(lifted + 2 * k), *guess = terms + k * SCREEN_TERMS;
    int *node = (int *)(guess + u);
    const double *F = fields.buf, *L = lob.buf, *C = cb.buf, *S = sb.buf, *A = aheadb.buf;
    const double *R = rimsb.buf, *U = candb.buf, *LO = ulob.buf, *HI = uhib.buf;
    const unsigned char *LEARNED = learnedb.buf, *REAR = rearb.buf;
    const float *V = vb.buf, *OM = omb.buf, *SP = spreadb.buf, *BI = byib.buf, *BC = bycb.buf;
    double *TI = tightb.buf;
    unsigned char *ST = statusb.buf;
    const Py_ssize_t grid_rows = nodes / cols;
    int off_grid = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        const double c = C[i], s_ = S[i];
        const double cx = L[3 * i] + side / 2, cy = L[3 * i + 1] + side / 2;
        off_grid = cell_nodes(cx, cy, c, s_, A, R, k, x0, y0, f, (double)grid_rows, (int)cols,
                              node, dxs, dys);
        if (off_grid) break;
        cell_points(F, nodes, node, dxs, dys, A, k, c, s_, side, dth, tail, O, k);
        const int verdict = tighten_cell(O + HLO * k, O + HHI * k, TI + RS[i] * k, LEARNED, k, level);
        if (verdict) {
            ST[i] = verdict == 1 ? S_OUTSIDE : S_CERTIFIED;
            continue;
        }
        const float *bc = BC + i * k;
        int64_t *tries = BEST + i * m;
        if (screen) {
            cell_terms(O, k, A, k, side, dth, level, alpha, recovery, terms);
            screen_cell(terms, bc, k, V, OM, SP, BI, u, guess);
            best_of(guess, u, tries, m);
        }
        unsigned char ok, near;
        tried_inputs(O, k, k, A, O + HLO * k, tries, m, U, mode, level, alpha, recovery, side, dth,
                     BI, u, bc, lifted, &ok, &near);
        if (ok)
            ST[i] = S_CERTIFIED;
        else if (!near && violated_cell(O, k, k, c, s_, A, R, LEARNED, REAR, LO, HI, U, u, level,
                                        alpha, recovery, most))
            ST[i] = S_VIOLATED;
        else
            ST[i] = S_UNKNOWN;
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(O);
    if (off_grid) {
        PyErr_SetString(PyExc_IndexError, "a barrier point lies off the floor's grid");
        goto done;
    }
    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&fields);
    PyBuffer_Release(&lob);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&aheadb);
    PyBuffer_Release(&rimsb);
    PyBuffer_Release(&learnedb);
    PyBuffer_Release(&rearb);
    PyBuffer_Release(&tightb);
    PyBuffer_Release(&restb);
    PyBuffer_Release(&candb);
    PyBuffer_Release(&ulob);
    PyBuffer_Release(&uhib);
    PyBuffer_Release(&vb);
    PyBuffer_Release(&omb);
    PyBuffer_Release(&spreadb);
    PyBuffer_Release(&byib);
    PyBuffer_Release(&bycb);
    PyBuffer_Release(&bestb);
    PyBuffer_Release(&statusb);
    return result;
}

static PyMethodDef methods[] = {
    {"starts", cells_starts, METH_VARARGS,
     "Per cell and point of a heading sector: its box's first floor square; per point its span."},
    {"windows", cells_windows, METH_VARARGS,
     "Per cell and point: the extreme of the floor's square bounds over its window of squares."},
    {"classify", cells_classify, METH_VARARGS,
     "Per cell past the squares' bounds: its status, from expand to the violation search."},
    {"expand", cells_expand, METH_VARARGS,
     "The Taylor data and h's range at every (cell, point) (bounds._expand, _h_range)."},
    {"screen", cells_screen, METH_VARARGS,
     "Per band cell: the candidates of largest guess (bounds._screen, bounds._best)."},
    {"bounded", cells_bounded, METH_VARARGS,
     "Per band cell: some tried input's row bounds >= 0 at every point; its rows' values >= 0."},
    {"violated", cells_violated, METH_VARARGS,
     "Per cell: its centre state provably in S with no bounded input meeting its rows."},
    {"tighten", cells_tighten, METH_VARARGS,
     "Per cell: h's range narrowed by the squares' bounds; outside, stopping serves, or the band."},
    {"feasible_rows", cells_feasible_rows, METH_VARARGS,
     "Per state: some input of the box meets every used row (rows.feasible_rows)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_cells",
    "The verification's per-cell arithmetic compiled (casl/verification/_cells.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__cells(void) { return PyModule_Create(&module); }
