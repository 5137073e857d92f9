/* The verification's per-cell arithmetic (casl/verification/_cells_core.h says what each
 * function computes; casl/verification/_cells.pyx checks the arrays and calls them; its Python
 * face is casl/verification/compiled.py):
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
 * Plain C, no Python API: the arrays' checks (sizes, indices) are the caller's (_cells.pyx).
 */
#include "_cells_core.h"

#include <math.h>
#include <stdlib.h>

#define CELLS_FIELD_NAME(field, name) #name,
const char *const cells_field_names[CELLS_N_OUT] = {CELLS_TAYLOR(CELLS_FIELD_NAME)};
#undef CELLS_FIELD_NAME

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
WIDEST static void cell_points(const cells_floor *restrict fl, const int *restrict node,
                               const double *restrict dx_,
                               const double *restrict dy_, const double *restrict A, ptrdiff_t k,
                               double c, double s, double side, double dth, double tail,
                               double *restrict O, ptrdiff_t nk) {
    const double half = side / 2, r_th = dth / 2;
    const double *restrict H = fl->h, *restrict GX0 = fl->gx, *restrict GY0 = fl->gy;
    const double *restrict HXX = fl->hxx, *restrict HXY = fl->hxy, *restrict HYY = fl->hyy;
    const double *restrict THIRD = fl->third, *restrict M = fl->m, *restrict T = fl->t;
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC ivdep /* the fields' stores never overlap (nk >= k): vectorise without alias checks */
#endif
    for (ptrdiff_t j = 0; j < k; j++) {
        const double ell = A[j], dx = dx_[j], dy = dy_[j];
        const ptrdiff_t at = (ptrdiff_t)node[j];
        const double h = H[at], gx0 = GX0[at];
        const double gy0 = GY0[at], hxx = HXX[at];
        const double hxy = HXY[at], hyy = HYY[at];
        const double third = THIRD[at], m = M[at];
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
        O[TT * nk + j] = T[at];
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
                             const double *restrict R, ptrdiff_t k, double x0, double y0,
                             double f, double rows, int cols, int *restrict node,
                             double *restrict dx, double *restrict dy) {
    int off = 0;
    for (ptrdiff_t j = 0; j < k; j++) {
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
static void cell_terms(const double *restrict O, ptrdiff_t nk, const double *restrict A,
                       ptrdiff_t k, double side, double dth, double level, double alpha,
                       double below, float *restrict t) {
    const double r_xy = side / sqrt(2.0), r_th = dth / 2;
    for (ptrdiff_t j = 0; j < k; j++, t += CELLS_SCREEN_TERMS) {
        const double rho = side / sqrt(2.0) + A[j] * dth / 2, sl = O[HC * nk + j] - level;
        t[0] = (float)O[GE * nk + j];
        t[1] = (float)(A[j] * O[GP * nk + j]);
        t[2] = (float)(sl >= 0 ? alpha * sl : below * sl);
        t[3] = (float)(O[TT * nk + j] * (rho * rho) + 2 * O[MM * nk + j] * r_xy * r_th +
                       O[GG * nk + j] * (r_th * r_th));
    }
}

int cells_expand(const cells_floor *fl, const cells_points *p, const double *lo, const double *cos,
                 const double *sin, ptrdiff_t n, double side, double dth, double tail,
                 double level, double alpha, double below, double *out, float *terms) {
    const ptrdiff_t k = p->k, nk = n * k;
    /* per point of a cell: its node, and its offset from it */
    int *node = malloc(k * sizeof(int) + 1);
    double *dxs = malloc(2 * k * sizeof(double) + 1), *dys = dxs + k;
    int off_grid = 0;
    if (node == NULL || dxs == NULL) {
        free(node);
        free(dxs);
        return CELLS_NO_MEMORY;
    }
    for (ptrdiff_t i = 0; i < n && !off_grid; i++) {
        const double c = cos[i], s = sin[i];
        const double cx = lo[3 * i] + side / 2, cy = lo[3 * i + 1] + side / 2;
        off_grid = cell_nodes(cx, cy, c, s, p->ahead, p->rims, k, fl->x0, fl->y0, fl->f,
                              (double)fl->rows, (int)fl->cols, node, dxs, dys);
        if (off_grid) break;
        double *o = out + i * k;
        cell_points(fl, node, dxs, dys, p->ahead, k, c, s, side, dth, tail, o, nk);
        cell_terms(o, nk, p->ahead, k, side, dth, level, alpha, below,
                   terms + i * k * CELLS_SCREEN_TERMS);
    }
    free(node);
    free(dxs);
    return off_grid ? CELLS_OFF_GRID : CELLS_OK;
}

/* np.minimum in single precision (NaN wins), as a select. */
static inline float sel_minf(float a, float b) {
    return a != a ? a : (b != b ? b : (a < b ? a : b));
}

/* One cell's guess of each of the u candidates (bounds._screen for one cell): over its k points
 * (terms t, 4 per point; exempt: the cell's exemptions), the least of t0 v + t1 omega + t3 spread
 * + (t2 + exempt) + lift, in single precision and in that order. */
WIDEST static void screen_cell(const float *restrict t, const float *restrict exempt, ptrdiff_t k,
                               const float *restrict v, const float *restrict om,
                               const float *restrict spread, const float *restrict lift,
                               ptrdiff_t u, float *restrict guess) {
    for (ptrdiff_t q = 0; q < u; q++) guess[q] = INFINITY;
    for (ptrdiff_t j = 0; j < k; j++) {
        const float t0 = t[CELLS_SCREEN_TERMS * j], t1 = t[CELLS_SCREEN_TERMS * j + 1];
        const float t3 = t[CELLS_SCREEN_TERMS * j + 3];
        const float base = t[CELLS_SCREEN_TERMS * j + 2] + exempt[j]; /* phi, exempted or not */
        const float *sp = spread + j * u, *lf = lift + j * u;
        for (ptrdiff_t q = 0; q < u; q++) {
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
static void best_of(const float *guess, ptrdiff_t u, int64_t *best, ptrdiff_t m) {
    ptrdiff_t kept = 0;
    float value[CELLS_MOST_TRIES];
    for (ptrdiff_t q = 0; q < u; q++) {
        const float g = guess[q];
        ptrdiff_t at = kept; /* after every kept guess not worse than g */
        while (at > 0 && (g == g) && (value[at - 1] != value[at - 1] || value[at - 1] < g)) at--;
        if (at >= m) continue;
        for (ptrdiff_t r = (kept < m ? kept : m - 1); r > at; r--) {
            value[r] = value[r - 1];
            best[r] = best[r - 1];
        }
        value[at] = g;
        best[at] = (int64_t)q;
        if (kept < m) kept++;
    }
}

int cells_screen(const float *terms, ptrdiff_t k, const int64_t *rows, ptrdiff_t nb,
                 const float *exempt, const float *v, const float *omega, const float *spread,
                 const float *lift, ptrdiff_t u, int64_t *best, ptrdiff_t m) {
    float *guess = malloc(u * sizeof(float) + 1);
    if (guess == NULL) return CELLS_NO_MEMORY;
    for (ptrdiff_t b = 0; b < nb; b++) {
        screen_cell(terms + rows[b] * k * CELLS_SCREEN_TERMS, exempt + b * k, k, v, omega, spread,
                    lift, u, guess);
        best_of(guess, u, best + b * m, m);
    }
    free(guess);
    return CELLS_OK;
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
static inline void input_rows_of(const double *restrict X, ptrdiff_t nk, ptrdiff_t k,
                                 const double *restrict A, const double *restrict hl, double v,
                                 double om, int mode, const int two, double level, double alpha,
                                 double recovery, double side, double dth,
                                 const float *restrict bi, ptrdiff_t u,
                                 const float *restrict bc, double *restrict bound,
                                 double *restrict value) {
    const double half = side / 2, r_xy = side / sqrt(2.0), r_th = dth / 2;
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC ivdep
#endif
    for (ptrdiff_t j = 0; j < k; j++) {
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

WIDEST static void input_rows(const double *restrict X, ptrdiff_t nk, ptrdiff_t k,
                              const double *restrict A, const double *restrict hl, double v,
                              double om, int mode, double level, double alpha, double recovery,
                              double side, double dth, const float *restrict bi, ptrdiff_t u,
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
static void tried_inputs(const double *restrict X, ptrdiff_t nk, ptrdiff_t k,
                         const double *restrict A, const double *restrict hl,
                         const int64_t *restrict tries, ptrdiff_t m, const double *restrict U,
                         int mode, double level, double alpha, double recovery, double side,
                         double dth, const float *restrict bi, ptrdiff_t u,
                         const float *restrict bc, double *restrict lifted,
                         unsigned char *ok, unsigned char *near) {
    unsigned char any_ok = 0, any_near = 0;
    for (ptrdiff_t t = 0; t < m && !(any_ok && any_near); t++) {
        const ptrdiff_t cand = (ptrdiff_t)tries[t];
        input_rows(X, nk, k, A, hl, U[2 * cand], U[2 * cand + 1], mode, level, alpha, recovery,
                   side, dth, bi + cand, u, bc, lifted, lifted + k);
        int all_ok = 1, all_near = 1;
        for (ptrdiff_t j = 0; j < k; j++) {
            all_ok &= lifted[j] >= 0;
            all_near &= lifted[k + j] >= 0;
        }
        any_ok |= (unsigned char)all_ok;
        any_near |= (unsigned char)all_near;
    }
    *ok = any_ok;
    *near = any_near;
}

int cells_bounded(const double *X, ptrdiff_t n, ptrdiff_t k, const int64_t *rows, ptrdiff_t nb,
                  const double *hlo, const int64_t *tries, ptrdiff_t m, const cells_rule *r,
                  const float *by_input, const float *by_cell, const double *ahead, double side,
                  double dth, unsigned char *ok, unsigned char *near) {
    const ptrdiff_t nk = n * k;
    double *lifted = malloc(2 * k * sizeof(double) + 1); /* one input's rows: bound, value */
    if (lifted == NULL) return CELLS_NO_MEMORY;
    for (ptrdiff_t b = 0; b < nb; b++) {
        const ptrdiff_t i = (ptrdiff_t)rows[b];
        tried_inputs(X + i * k, nk, k, ahead, hlo + b * k, tries + b * m, m, r->candidates,
                     r->mode, r->level, r->alpha, r->recovery, side, dth, by_input, r->u,
                     by_cell + b * k, lifted, ok + b, near + b);
    }
    free(lifted);
    return CELLS_OK;
}

/* rows.feasible_rows for one state: whether some u of the box meets c_r . u >= d_r for each of
 * the n rows. Exact: a non-empty polygon has a vertex where two lines (box edges or rows) cross,
 * so some such crossing, inside the box, meets every row (to feasible_rows' tolerances). */
static int feasible(const double (*c)[2], const double *d, int n, const double *lo,
                    const double *hi) {
    double pts[4 + 4 * CELLS_MOST_ROWS + CELLS_MOST_ROWS * (CELLS_MOST_ROWS - 1) / 2][2];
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
static int violated_cell(const double *restrict X, ptrdiff_t nk, ptrdiff_t k, double c,
                         double s, const double *restrict A, const double *restrict R,
                         const unsigned char *restrict LEARNED, const unsigned char *restrict REAR,
                         const double *restrict LO, const double *restrict HI,
                         const double *restrict U, ptrdiff_t u, double level, double alpha,
                         double recovery, int most) {
    const double reach0 = fmax(fabs(LO[0]), fabs(HI[0])), reach1 = fmax(fabs(LO[1]), fabs(HI[1]));
    int in_s = 1, count = 0;
    double sc[CELLS_MOST_ROWS][2], sd[CELLS_MOST_ROWS], slack[CELLS_MOST_ROWS];
    for (ptrdiff_t j = 0; j < k; j++) {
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
        for (ptrdiff_t q = 0; q < u && !shown; q++) {
            int meets = 1;
            for (int r = 0; r < count && meets; r++)
                meets = sc[r][0] * U[2 * q] + sc[r][1] * U[2 * q + 1] - sd[r] >= 0.0;
            shown = meets;
        }
        bad = !shown && !feasible((const double (*)[2])sc, sd, count, LO, HI);
    }
    return bad;
}

void cells_violated(const double *X, ptrdiff_t n, const int64_t *rows, ptrdiff_t nb,
                    const double *cos, const double *sin, const cells_points *p,
                    const cells_rule *r, int most, unsigned char *out) {
    const ptrdiff_t k = p->k, nk = n * k;
    for (ptrdiff_t b = 0; b < nb; b++)
        out[b] = (unsigned char)violated_cell(X + rows[b] * k, nk, k, cos[b], sin[b], p->ahead,
                                              p->rims, p->learned, p->rear, r->u_min, r->u_max,
                                              r->candidates, r->u, r->level, r->alpha,
                                              r->recovery, most);
}

void cells_feasible_rows(const double *c, const double *d, const unsigned char *used, ptrdiff_t n,
                         ptrdiff_t k, const double *u_min, const double *u_max,
                         unsigned char *out) {
    for (ptrdiff_t i = 0; i < n; i++) {
        double ci[CELLS_MOST_ROWS][2], di[CELLS_MOST_ROWS];
        int m = 0;
        for (ptrdiff_t r = 0; r < k; r++)
            if (used[i * k + r]) {
                ci[m][0] = c[2 * (i * k + r)];
                ci[m][1] = c[2 * (i * k + r) + 1];
                di[m] = d[i * k + r];
                m++;
            }
        out[i] = (unsigned char)feasible((const double (*)[2])ci, di, m, u_min, u_max);
    }
}

/* One cell's range of h (lo, hi at its k points) narrowed by its row t of the squares' bounds
 * (which takes the narrowed bounds): 1 outside, 2 stopping serves, else 0 (tighten's verdict). */
static int tighten_cell(double *restrict lo, double *restrict hi, double *restrict t,
                        const unsigned char *restrict LEARNED, ptrdiff_t k, double level) {
    int outside = 0, stop = 1;
    for (ptrdiff_t j = 0; j < k; j++) {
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

void cells_tighten(double *X, ptrdiff_t n, ptrdiff_t k, double *tight, const int64_t *rest,
                   const unsigned char *learned, double level, unsigned char *verdict) {
    const ptrdiff_t nk = n * k;
    for (ptrdiff_t i = 0; i < n; i++)
        verdict[i] = (unsigned char)tighten_cell(X + HLO * nk + i * k, X + HHI * nk + i * k,
                                                 tight + rest[i] * k, learned, k, level);
}

/* floor._Floor.index: the square holding coordinate x of an axis starting at o, rounded outward
 * by `out` (-1 down, +1 up). */
static inline double square_of(double x, double o, double f, double out) {
    return floor((x - o) / f + (0.5 + out * 1e-7));
}

int cells_starts(const double *lo, const double *cmin, const double *cmax, const double *smin,
                 const double *smax, ptrdiff_t n, double side, const double *ahead,
                 const double *rims, ptrdiff_t k, double x0, double y0, double f, ptrdiff_t rows,
                 ptrdiff_t cols, int64_t *a0, int64_t *b0, int64_t *wa, int64_t *wb) {
    int off = 0;
    for (ptrdiff_t j = 0; j < k; j++) wa[j] = wb[j] = 0;
    for (ptrdiff_t i = 0; i < n; i++)
        for (ptrdiff_t j = 0; j < k; j++) {
            const double x = lo[3 * i], y = lo[3 * i + 1];
            const double a = square_of(x + ahead[j] * cmin[i] + rims[2 * j], x0, f, -1);
            const double b = square_of(y + ahead[j] * smin[i] + rims[2 * j + 1], y0, f, -1);
            const double a1 = square_of(x + side + ahead[j] * cmax[i] + rims[2 * j], x0, f, 1);
            const double b1 = square_of(y + side + ahead[j] * smax[i] + rims[2 * j + 1], y0, f, 1);
            off |= !(a >= 0 && a < (double)rows && b >= 0 && b < (double)cols);
            a0[i * k + j] = (int64_t)a;
            b0[i * k + j] = (int64_t)b;
            const int64_t da = (int64_t)a1 - (int64_t)a, db = (int64_t)b1 - (int64_t)b;
            wa[j] = da > wa[j] ? da : wa[j];
            wb[j] = db > wb[j] ? db : wb[j];
        }
    if (off) return CELLS_OFF_GRID;
    for (ptrdiff_t j = 0; j < k && n; j++) {
        wa[j] += 1;
        wb[j] += 1;
    }
    return CELLS_OK;
}

void cells_windows(const double *hlo, const double *hhi, ptrdiff_t rows, ptrdiff_t cols,
                   const int64_t *a0, const int64_t *b0, const int64_t *wa, const int64_t *wb,
                   const unsigned char *learned, ptrdiff_t n, ptrdiff_t k, double *out) {
    for (ptrdiff_t i = 0; i < n; i++)
        for (ptrdiff_t j = 0; j < k; j++) {
            const ptrdiff_t a = a0[i * k + j], b = b0[i * k + j];
            const ptrdiff_t a1 = a + wa[j] < rows ? a + wa[j] : rows;
            const ptrdiff_t b1 = b + wb[j] < cols ? b + wb[j] : cols;
            double best;
            if (learned[j]) {
                best = -INFINITY;
                for (ptrdiff_t r = a; r < a1; r++)
                    for (ptrdiff_t c = b; c < b1; c++)
                        best = hhi[r * cols + c] > best ? hhi[r * cols + c] : best;
            } else {
                best = INFINITY;
                for (ptrdiff_t r = a; r < a1; r++)
                    for (ptrdiff_t c = b; c < b1; c++)
                        best = hlo[r * cols + c] < best ? hlo[r * cols + c] : best;
            }
            out[i * k + j] = best;
        }
}

int cells_classify(const cells_floor *fl, const cells_points *p, const cells_rule *r,
                   const double *lo, const double *cos, const double *sin, ptrdiff_t n,
                   double side, double dth, double tail, double *tight, const int64_t *rest,
                   const float *v, const float *omega, const float *spread, const float *by_input,
                   const float *by_cell, int64_t *best, ptrdiff_t m, int screen, int most,
                   unsigned char *status) {
    const ptrdiff_t k = p->k, u = r->u;
    /* one cell's scratch: its Taylor data (CELLS_N_OUT fields of k points), its points' nodes and
     * offsets, its screen's terms and guesses, one input's rows */
    const size_t doubles = (size_t)(CELLS_N_OUT * k + 2 * k + 2 * k);
    const size_t floats = (size_t)(k * CELLS_SCREEN_TERMS + u);
    double *O = malloc(doubles * sizeof(double) + floats * sizeof(float) + k * sizeof(int) + 1);
    if (O == NULL) return CELLS_NO_MEMORY;
    double *dxs = O + CELLS_N_OUT * k, *dys = dxs + k, *lifted = dys + k;
    float *terms = (float *)(lifted + 2 * k), *guess = terms + k * CELLS_SCREEN_TERMS;
    int *node = (int *)(guess + u);
    int off_grid = 0;
    for (ptrdiff_t i = 0; i < n; i++) {
        const double c = cos[i], s_ = sin[i];
        const double cx = lo[3 * i] + side / 2, cy = lo[3 * i + 1] + side / 2;
        off_grid = cell_nodes(cx, cy, c, s_, p->ahead, p->rims, k, fl->x0, fl->y0, fl->f,
                              (double)fl->rows, (int)fl->cols, node, dxs, dys);
        if (off_grid) break;
        cell_points(fl, node, dxs, dys, p->ahead, k, c, s_, side, dth, tail, O, k);
        const int verdict = tighten_cell(O + HLO * k, O + HHI * k, tight + rest[i] * k,
                                         p->learned, k, r->level);
        if (verdict) {
            status[i] = verdict == 1 ? CELLS_OUTSIDE : CELLS_CERTIFIED;
            continue;
        }
        const float *bc = by_cell + i * k;
        int64_t *tries = best + i * m;
        if (screen) {
            cell_terms(O, k, p->ahead, k, side, dth, r->level, r->alpha, r->recovery, terms);
            screen_cell(terms, bc, k, v, omega, spread, by_input, u, guess);
            best_of(guess, u, tries, m);
        }
        unsigned char ok, near;
        tried_inputs(O, k, k, p->ahead, O + HLO * k, tries, m, r->candidates, r->mode, r->level,
                     r->alpha, r->recovery, side, dth, by_input, u, bc, lifted, &ok, &near);
        if (ok)
            status[i] = CELLS_CERTIFIED;
        else if (!near && violated_cell(O, k, k, c, s_, p->ahead, p->rims, p->learned, p->rear,
                                        r->u_min, r->u_max, r->candidates, u, r->level, r->alpha,
                                        r->recovery, most))
            status[i] = CELLS_VIOLATED;
        else
            status[i] = CELLS_UNKNOWN;
    }
    free(O);
    return off_grid ? CELLS_OFF_GRID : CELLS_OK;
}
