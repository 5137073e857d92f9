/* The unicycle filter's step compiled: the footprint rows from the lattice window sums and the
 * small QP, in one call with no Python objects on the way (casl/filter/compiled.py builds it).
 *
 * It is the same step as SafetyFilter._footprint_step in Python: the rows of
 * casl.local_kernel._Lattice.footprint_rows (h and grad h at each barrier point from the window of
 * lattice weights round the chair, the Gaussian factored over the axes), then
 * casl.filter.qp._solve2 / _solve_polygon / _least_violating on them, operation for operation and
 * in the same order, so that both give the same input to rounding (tests/test_filter_compiled.py).
 * Only the window sums differ in form: each point's factors e_i = exp(k (s i - q)^2) come from a
 * recurrence outward from the node nearest q (two exponentials per point and axis instead of n;
 * each factor falls monotonically there, so nothing overflows and the far ones underflow to 0).
 *
 * PointStep, a Step with its own constructor, is the planar single integrator's step
 * (casl.filter.points): h and grad h at the points x + o_k are its rows, solved the same way.
 *
 * Plain C and the CPython API only (no numpy headers): the model's arrays are copied in once.
 * The interpreter's lock is held throughout, so one object's scratch space is never shared.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define HOLD_SLACK 1e-6 /* casl.filter.config.HOLD_SLACK */
#define REAR 1          /* casl.filter.sectors.REAR: a point's kind in a sector */
#define FRONT 2         /* casl.filter.sectors.FRONT */

#ifndef M_PI /* not in strict C: the double Python's math.pi is */
#define M_PI 3.14159265358979323846
#endif

typedef struct {
    double x0, y0, step, k, inv_s2;
    double c1, c2; /* exp(k step^2) and its square (factors) */
    Py_ssize_t off, n, last0, last1, cols;
    double *padded; /* (rows, cols): [Theta, x Theta, y Theta] side by side per lattice row j */
    Py_ssize_t rows;
} Lattice;

typedef struct {
    int k;
    double *ahead, *rx, *ry;
    unsigned char *rear; /* each point's kind: 0 carried, REAR or FRONT */
} Sector;

typedef struct {
    double c0, c1, d;
} Row;

typedef struct {
    int o0, o1, o2; /* the candidate's place in qp._candidates' order: (0, k, 0) or (1, j, k) */
    double u0, u1;
} Cand;

typedef struct {
    double cost;
    int o0, o1, o2;
    double u0, u1;
} Meeting;

typedef struct {
    PyObject_HEAD
    int n_lat;
    Lattice *lat;
    int n_sec;
    Sector *sec;
    int n_cuts;
    double *cuts;
    double bias, alpha, alpha_level, level, recovery;
    double front_level; /* FilterConfig.front_level (used only where a sector has FRONT points) */
    int hold;        /* FilterConfig.below_level == "hold" */
    double creep;    /* FilterConfig.creep_speed with a margins model, 0 for none */
    int has_rear;    /* some sector has a rear point (SafetyFilter._has_rear) */
    double w0, w1;   /* the polygon's weights (SafetyFilter._w2) */
    double iw0, iw1; /* one row's inverse weights (SafetyFilter._inverse_weights) */
    int kmax, nmax;
    double *table;   /* (kmax, 3): c0, c1, h - bias */
    double *ex, *ey, *acc; /* (GROUP, nmax), (GROUP, nmax), (GROUP, 3 nmax) */
    Row *rows, *work, *behind; /* behind: the rear points' rows among rows */
    double *slacks;
    double *scores; /* (cap + 7): each least-violating candidate's worst row */
    Cand *found, *fresh;
    Meeting *meeting;
    int cap; /* candidates found at most: kmax singles + kmax (kmax - 1) / 2 crossings */
} Step;

/* ---------------------------------------------------------------------------------------------
 * The rows: casl.local_kernel._Lattice.footprint_rows, summed over the lattices.
 */

/* Python's float floor division a // b (Objects/floatobject.c), for the same window. */
static double py_floordiv(double vx, double wx) {
    double mod = fmod(vx, wx);
    double div = (vx - mod) / wx;
    double floordiv;
    if (mod) {
        if ((wx < 0) != (mod < 0)) {
            div -= 1.0;
        }
    }
    if (div) {
        floordiv = floor(div);
        if (div - floordiv > 0.5) floordiv += 1.0;
    } else {
        floordiv = copysign(0.0, vx / wx);
    }
    return floordiv;
}

/* e[i] = exp(k (s i - q)^2) for i = 0 .. n - 1, outward from the node m nearest q. With d = s m -
 * q and E = exp(k s d), the ratio of the next factor to the right is c1 E^2 and to the left c1 /
 * E^2 (c1 = exp(k s^2)), each ratio then multiplied by c2 = c1^2 per node: both fall from m on,
 * so nothing overflows and the far factors underflow to 0. Two exponentials instead of n. */
static void factors(double *restrict e, Py_ssize_t n, double s, double k, double c1, double c2,
                    double q) {
    double fm = floor(q / s + 0.5);
    if (fm < 0) fm = 0;
    if (fm > (double)(n - 1)) fm = (double)(n - 1);
    Py_ssize_t m = (Py_ssize_t)fm;
    double d = s * fm - q;
    double peak = exp(k * d * d), grow = exp(k * s * d);
    grow *= grow;
    e[m] = peak;
    double v = peak, r = c1 * grow;
    for (Py_ssize_t i = m + 1; i < n; i++) {
        v *= r;
        r *= c2;
        e[i] = v;
    }
    v = peak;
    r = c1 / grow;
    for (Py_ssize_t i = m - 1; i >= 0; i--) {
        v *= r;
        r *= c2;
        e[i] = v;
    }
}

enum { GROUP = 4 }; /* points whose window sums share each load of the window's weights */

/* Where the compiler can pick the widest vectors at run time (GCC or clang on x86-64 Linux),
 * window_sums has an AVX2 version beside the baseline one: the same operations on each element,
 * so the same sums bit for bit, twice as many per instruction. */
#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__)
#define WIDEST __attribute__((target_clones("avx2", "default")))
#else
#define WIDEST
#endif

/* acc_t = e_x(t)' [Theta, x Theta, y Theta] (3 n per point) for `count` points; each sum runs
 * over the window's rows in order, so grouping changes no rounding. */
WIDEST static void window_sums(double *restrict acc, const double *restrict ex, const double *block,
                        Py_ssize_t n, Py_ssize_t cols, int count) {
    Py_ssize_t width = 3 * n;
    memset(acc, 0, sizeof(double) * (size_t)(GROUP * width));
    if (count == GROUP) {
        double *restrict a0 = acc, *restrict a1 = acc + width, *restrict a2 = acc + 2 * width;
        double *restrict a3 = acc + 3 * width;
        for (Py_ssize_t r = 0; r < n; r++) {
            const double *restrict line = block + r * cols;
            double e0 = ex[r], e1 = ex[n + r], e2 = ex[2 * n + r], e3 = ex[3 * n + r];
            for (Py_ssize_t q = 0; q < width; q++) {
                double v = line[q];
                a0[q] += e0 * v;
                a1[q] += e1 * v;
                a2[q] += e2 * v;
                a3[q] += e3 * v;
            }
        }
        return;
    }
    for (int t = 0; t < count; t++) {
        double *restrict at = acc + t * width;
        for (Py_ssize_t r = 0; r < n; r++) {
            const double *restrict line = block + r * cols;
            double er = ex[t * n + r];
            for (Py_ssize_t q = 0; q < width; q++) at[q] += er * line[q];
        }
    }
}

/* Add one lattice's rows (c0, c1, h) at the sector's points to self->table; 0 if no node near. */
static void lattice_rows(Step *self, const Lattice *L, const Sector *S, double x, double y,
                         double cs, double sn) {
    Py_ssize_t n = L->n;
    /* the window's first column and row, compared as doubles before any cast (far states) */
    double fi = py_floordiv(x - L->x0, L->step) - (double)L->off;
    double fj = py_floordiv(y - L->y0, L->step) - (double)L->off;
    if (!(-n < fi && fi < (double)(L->last0 - n) && -n < fj && fj < (double)(L->last1 - n)))
        return;
    Py_ssize_t i = (Py_ssize_t)fi, j = (Py_ssize_t)fj;
    double wx0 = L->x0 + L->step * (double)i, wy0 = L->y0 + L->step * (double)j;
    const double *block = L->padded + (i + n) * L->cols + 3 * (j + n);
    double a = x - wx0, b = y - wy0, g = L->inv_s2;
    double *ex = self->ex, *ey = self->ey, *acc = self->acc;
    for (int p0 = 0; p0 < S->k; p0 += GROUP) {
        int count = S->k - p0 < GROUP ? S->k - p0 : GROUP;
        for (int t = 0; t < count; t++) {
            double ell = S->ahead[p0 + t];
            factors(ex + t * n, n, L->step, L->k, L->c1, L->c2, a + ell * cs + S->rx[p0 + t]);
            factors(ey + t * n, n, L->step, L->k, L->c1, L->c2, b + ell * sn + S->ry[p0 + t]);
        }
        window_sums(acc, ex, block, n, L->cols, count);
        for (int t = 0; t < count; t++) {
            int p = p0 + t;
            const double *at = acc + t * 3 * n, *et = ey + t * n;
            double h = 0.0, tx = 0.0, ty = 0.0;
            for (Py_ssize_t q = 0; q < n; q++) {
                h += et[q] * at[3 * q];
                tx += et[q] * at[3 * q + 1];
                ty += et[q] * at[3 * q + 2];
            }
            /* grad h . (cos, sin) and l grad h . (-sin, cos) at p = (x, y) + l (cos, sin) + r */
            double ell = S->ahead[p], rx = S->rx[p], ry = S->ry[p];
            double along = x * cs + y * sn + ell + rx * cs + ry * sn;
            double side = y * cs - x * sn + ry * cs - rx * sn;
            double *row = self->table + 3 * p;
            row[0] += g * (cs * tx + sn * ty) - g * h * along;
            row[1] += g * ell * (cs * ty - sn * tx) - g * ell * h * side;
            row[2] += h;
        }
    }
}

/* The sector of heading th: casl.filter.sectors._HeadingSectors.at. */
static const Sector *sector_at(const Step *self, double th) {
    double t = fmod(th, 2.0 * M_PI); /* Python's th % (2 pi): the result takes the divisor's sign */
    if (t && t < 0) t += 2.0 * M_PI; /* which may round to 2 pi itself, as in Python */
    int lo = 0, hi = self->n_cuts; /* bisect.bisect_right(cuts, t) */
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (t < self->cuts[mid])
            hi = mid;
        else
            lo = mid + 1;
    }
    return &self->sec[lo % self->n_sec];
}

/* ---------------------------------------------------------------------------------------------
 * The QP: casl.filter.qp, operation for operation.
 */

/* Python's min(a, b) and max(a, b): the first on a tie. */
static double pymin(double a, double b) { return b < a ? b : a; }
static double pymax(double a, double b) { return b > a ? b : a; }

typedef struct {
    double u0, u1, g;
    int active, feasible;
} One;

/* qp._solve2: min |u - un|_W^2 s.t. c . u >= d and the box. */
static One solve2(double c0, double c1, double d, double l0, double l1, double h0, double h1,
                  double n0, double n1, double iw0, double iw1) {
    One out;
    double u0 = n0 < l0 ? l0 : n0 > h0 ? h0 : n0;
    double u1 = n1 < l1 ? l1 : n1 > h1 ? h1 : n1;
    double g = c0 * u0 + c1 * u1;
    if (g >= d) {
        out = (One){u0, u1, g, 0, 1};
        return out;
    }
    double b0 = c0 > 0 ? h0 : c0 < 0 ? l0 : (l0 > 0 ? l0 : h0 < 0 ? h0 : 0.0);
    double b1 = c1 > 0 ? h1 : c1 < 0 ? l1 : (l1 > 0 ? l1 : h1 < 0 ? h1 : 0.0);
    double g_best = c0 * b0 + c1 * b1;
    if (g_best < d) {
        out = (One){b0, b1, g_best, 1, 0};
        return out;
    }
    double e0 = c0 * iw0, e1 = c1 * iw1;
    double breaks[4];
    int nb = 0;
    if (e0 != 0.0) {
        double t0 = (l0 - n0) / e0, t1 = (h0 - n0) / e0;
        if (t0 > 0.0) breaks[nb++] = t0;
        if (t1 > 0.0) breaks[nb++] = t1;
    }
    if (e1 != 0.0) {
        double t0 = (l1 - n1) / e1, t1 = (h1 - n1) / e1;
        if (t0 > 0.0) breaks[nb++] = t0;
        if (t1 > 0.0) breaks[nb++] = t1;
    }
    for (int p = 1; p < nb; p++) { /* sort ascending */
        double v = breaks[p];
        int q = p - 1;
        while (q >= 0 && breaks[q] > v) {
            breaks[q + 1] = breaks[q];
            q--;
        }
        breaks[q + 1] = v;
    }
    double lam_prev = 0.0, phi_prev = g, lam = 0.0;
    int crossed = 0;
    for (int p = 0; p < nb; p++) {
        lam = breaks[p];
        double a0 = n0 + lam * e0, a1 = n1 + lam * e1;
        double phi = c0 * (a0 < l0 ? l0 : a0 > h0 ? h0 : a0) +
                     c1 * (a1 < l1 ? l1 : a1 > h1 ? h1 : a1);
        if (phi >= d) {
            lam = lam_prev + (d - phi_prev) * (lam - lam_prev) / (phi - phi_prev);
            crossed = 1;
            break;
        }
        lam_prev = lam;
        phi_prev = phi;
    }
    if (!crossed) lam = nb ? breaks[nb - 1] : 0.0; /* rounding: the last break, as qp._solve2 */
    double a0 = n0 + lam * e0, a1 = n1 + lam * e1;
    u0 = a0 < l0 ? l0 : a0 > h0 ? h0 : a0;
    u1 = a1 < l1 ? l1 : a1 > h1 ? h1 : a1;
    out = (One){u0, u1, c0 * u0 + c1 * u1, 1, 1};
    return out;
}

/* qp._worst: the least c . u - d over the rows. */
static double worst(const Row *rows, int nr, double u0, double u1) {
    double m = rows[0].c0 * u0 + rows[0].c1 * u1 - rows[0].d;
    for (int p = 1; p < nr; p++) {
        double s = rows[p].c0 * u0 + rows[p].c1 * u1 - rows[p].d;
        if (s < m) m = s;
    }
    return m;
}

typedef struct {
    double u0, u1, violation;
    int active, feasible;
} Solved;

/* qp._best_candidate over every row's optimum and every crossing (qp._candidates' order). */
static int best_candidate(const Row *rows, int nr, double l0, double l1, double h0, double h1,
                          double n0, double n1, double w0, double w1, double tol, double *b0,
                          double *b1) {
    double iw0 = 1.0 / w0, iw1 = 1.0 / w1, best_cost = INFINITY;
    int have = 0;
    for (int p = 0; p < nr; p++) {
        One o = solve2(rows[p].c0, rows[p].c1, rows[p].d, l0, l1, h0, h1, n0, n1, iw0, iw1);
        if (o.feasible && worst(rows, nr, o.u0, o.u1) >= -tol) {
            double cost = w0 * (o.u0 - n0) * (o.u0 - n0) + w1 * (o.u1 - n1) * (o.u1 - n1);
            if (cost < best_cost) {
                *b0 = o.u0, *b1 = o.u1, best_cost = cost, have = 1;
            }
        }
    }
    for (int p = 0; p < nr; p++) {
        double a0 = rows[p].c0, a1 = rows[p].c1, di = rows[p].d;
        for (int q = p + 1; q < nr; q++) {
            double bb0 = rows[q].c0, bb1 = rows[q].c1, dj = rows[q].d;
            double det = a0 * bb1 - a1 * bb0;
            if (fabs(det) > 1e-12) {
                double u0 = (di * bb1 - dj * a1) / det, u1 = (a0 * dj - bb0 * di) / det;
                if (l0 - 1e-9 <= u0 && u0 <= h0 + 1e-9 && l1 - 1e-9 <= u1 && u1 <= h1 + 1e-9) {
                    u0 = pymin(pymax(u0, l0), h0);
                    u1 = pymin(pymax(u1, l1), h1);
                    if (worst(rows, nr, u0, u1) >= -tol) {
                        double cost = w0 * (u0 - n0) * (u0 - n0) + w1 * (u1 - n1) * (u1 - n1);
                        if (cost < best_cost) {
                            *b0 = u0, *b1 = u1, best_cost = cost, have = 1;
                        }
                    }
                }
            }
        }
    }
    return have;
}

static int cand_order(const void *pa, const void *pb) {
    const Cand *a = pa, *b = pb;
    if (a->o0 != b->o0) return a->o0 < b->o0 ? -1 : 1;
    if (a->o1 != b->o1) return a->o1 < b->o1 ? -1 : 1;
    if (a->o2 != b->o2) return a->o2 < b->o2 ? -1 : 1;
    return 0;
}

/* qp._least_violating: of the candidates, the box's corners and its slowest inputs, the one whose
 * worst row falls shortest; of those within a thousandth of it, the slowest (the first on a
 * tie). */
static Solved least_violating(const Row *rows, int nr, const Cand *cands, int nc, double l0,
                              double l1, double h0, double h1, double *scores) {
    double still0 = l0 > 0 ? l0 : h0 < 0 ? h0 : 0.0;
    double still1 = l1 > 0 ? l1 : h1 < 0 ? h1 : 0.0;
    double box[7][2] = {{l0, l1}, {l0, h1}, {h0, l1}, {h0, h1},
                        {still0, still1}, {still0, l1}, {still0, h1}};
    int np_ = nc + 7;
    double top = -INFINITY;
    for (int p = 0; p < np_; p++) {
        double u0 = p < nc ? cands[p].u0 : box[p - nc][0];
        double u1 = p < nc ? cands[p].u1 : box[p - nc][1];
        scores[p] = worst(rows, nr, u0, u1);
        if (p == 0 || scores[p] > top) top = scores[p];
    }
    double cut = top - 1e-3 * (1 + fabs(top));
    double speed = INFINITY;
    int best = 0;
    for (int p = 0; p < np_; p++) {
        double u0 = p < nc ? cands[p].u0 : box[p - nc][0];
        if (scores[p] >= cut && fabs(u0) < speed) best = p, speed = fabs(u0);
    }
    double b0 = best < nc ? cands[best].u0 : box[best - nc][0];
    double b1 = best < nc ? cands[best].u1 : box[best - nc][1];
    double v = -scores[best];
    return (Solved){b0, b1, v > 0.0 ? v : 0.0, 1, 0};
}

/* qp._solve_polygon: rows enter one at a time, the most violated first. */
static Solved solve_polygon(Step *self, const Row *rows, int nr, double l0, double l1, double h0,
                            double h1, double n0, double n1) {
    double w0 = self->w0, w1 = self->w1;
    double iw0 = 1.0 / w0, iw1 = 1.0 / w1;
    double dmax = fabs(rows[0].d);
    for (int p = 1; p < nr; p++)
        if (fabs(rows[p].d) > dmax) dmax = fabs(rows[p].d);
    double tol = 1e-9 * (1.0 + dmax);
    double v0 = pymin(pymax(n0, l0), h0), v1 = pymin(pymax(n1, l1), h1);
    Row *work = self->work;
    Cand *found = self->found, *fresh = self->fresh;
    Meeting *meeting = self->meeting;
    int nw = 0, nf = 0, nm = 0;
    double *slacks = self->slacks;
    for (;;) {
        int at = 0;
        for (int p = 0; p < nr; p++) slacks[p] = rows[p].c0 * v0 + rows[p].c1 * v1 - rows[p].d;
        double slack = slacks[0];
        for (int p = 1; p < nr; p++)
            if (slacks[p] < slack) slack = slacks[p], at = p;
        if (slack >= -tol) return (Solved){v0, v1, slack < 0 ? -slack : 0.0, nw > 0, 1};
        Row row = rows[at];
        int seen = 0;
        for (int p = 0; p < nw; p++)
            if (work[p].c0 == row.c0 && work[p].c1 == row.c1 && work[p].d == row.d) seen = 1;
        if (seen) { /* rounding: the subset's optimum misses its own row */
            double b0, b1;
            if (best_candidate(rows, nr, l0, l1, h0, h1, n0, n1, w0, w1, tol, &b0, &b1)) {
                double v = -worst(rows, nr, b0, b1);
                return (Solved){b0, b1, v > 0.0 ? v : 0.0, 1, 1};
            }
            break;
        }
        double a0 = row.c0, a1 = row.c1, di = row.d;
        int k = nw, nn = 0;
        One o = solve2(a0, a1, di, l0, l1, h0, h1, n0, n1, iw0, iw1);
        if (o.feasible) fresh[nn++] = (Cand){0, k, 0, o.u0, o.u1};
        for (int j = 0; j < nw; j++) {
            double b0 = work[j].c0, b1 = work[j].c1, dj = work[j].d;
            double det = b0 * a1 - b1 * a0;
            if (fabs(det) > 1e-12) {
                double c0 = (dj * a1 - di * b1) / det, c1 = (b0 * di - a0 * dj) / det;
                if (l0 - 1e-9 <= c0 && c0 <= h0 + 1e-9 && l1 - 1e-9 <= c1 && c1 <= h1 + 1e-9)
                    fresh[nn++] =
                        (Cand){1, j, k, pymin(pymax(c0, l0), h0), pymin(pymax(c1, l1), h1)};
            }
        }
        int kept = 0;
        for (int p = 0; p < nm; p++)
            if (a0 * meeting[p].u0 + a1 * meeting[p].u1 - di >= -tol) meeting[kept++] = meeting[p];
        nm = kept;
        work[nw++] = row;
        for (int p = 0; p < nn; p++) {
            double c0 = fresh[p].u0, c1 = fresh[p].u1;
            int all = 1;
            for (int q = 0; q < nw && all; q++)
                if (!(work[q].c0 * c0 + work[q].c1 * c1 - work[q].d >= -tol)) all = 0;
            if (all) {
                double cost = w0 * (c0 - n0) * (c0 - n0) + w1 * (c1 - n1) * (c1 - n1);
                meeting[nm++] = (Meeting){cost, fresh[p].o0, fresh[p].o1, fresh[p].o2, c0, c1};
            }
            found[nf++] = fresh[p];
        }
        if (!nm) break;
        int best = 0; /* min(meeting): by cost, then the order tuple */
        for (int p = 1; p < nm; p++) {
            const Meeting *m = &meeting[p], *b = &meeting[best];
            if (m->cost < b->cost ||
                (m->cost == b->cost &&
                 (m->o0 < b->o0 || (m->o0 == b->o0 && (m->o1 < b->o1 ||
                                                       (m->o1 == b->o1 && m->o2 < b->o2))))))
                best = p;
        }
        v0 = meeting[best].u0, v1 = meeting[best].u1;
    }
    qsort(found, (size_t)nf, sizeof(Cand), cand_order);
    return least_violating(rows, nr, found, nf, l0, l1, h0, h1, self->scores);
}

/* ---------------------------------------------------------------------------------------------
 * The object.
 */

static void step_dealloc(Step *self) {
    for (int p = 0; p < self->n_lat; p++) PyMem_Free(self->lat[p].padded);
    for (int p = 0; p < self->n_sec; p++) {
        PyMem_Free(self->sec[p].ahead);
        PyMem_Free(self->sec[p].rx);
        PyMem_Free(self->sec[p].ry);
        PyMem_Free(self->sec[p].rear);
    }
    PyMem_Free(self->lat);
    PyMem_Free(self->sec);
    PyMem_Free(self->cuts);
    PyMem_Free(self->table);
    PyMem_Free(self->ex);
    PyMem_Free(self->ey);
    PyMem_Free(self->acc);
    PyMem_Free(self->rows);
    PyMem_Free(self->work);
    PyMem_Free(self->behind);
    PyMem_Free(self->slacks);
    PyMem_Free(self->scores);
    PyMem_Free(self->found);
    PyMem_Free(self->fresh);
    PyMem_Free(self->meeting);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* A copy of a C-contiguous buffer of `count` items of `format` ("d" or "B"), or NULL. */
static void *copy_buffer(PyObject *obj, const char *format, Py_ssize_t count, const char *what) {
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    size_t item = format[0] == 'd' ? sizeof(double) : 1;
    if (strcmp(view.format, format) != 0 || view.len != (Py_ssize_t)(count * item)) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items of format %s", what, count, format);
        PyBuffer_Release(&view);
        return NULL;
    }
    void *out = PyMem_Malloc(view.len > 0 ? (size_t)view.len : 1);
    if (out == NULL) {
        PyBuffer_Release(&view);
        PyErr_NoMemory();
        return NULL;
    }
    memcpy(out, view.buf, (size_t)view.len);
    PyBuffer_Release(&view);
    return out;
}

/* The step's workspace for at most K points in use (rows, candidates, the lattice windows'
   sums): shared by the unicycle's Step and the single integrator's PointStep. */
static int alloc_workspace(Step *self, int K) {
    int n = self->nmax;
    self->cap = K + K * (K - 1) / 2 + 1;
    self->table = PyMem_Calloc((size_t)K * 3, sizeof(double));
    self->ex = PyMem_Calloc((size_t)(GROUP * n), sizeof(double));
    self->ey = PyMem_Calloc((size_t)(GROUP * n), sizeof(double));
    self->acc = PyMem_Calloc((size_t)(GROUP * 3 * n), sizeof(double));
    self->rows = PyMem_Calloc((size_t)K, sizeof(Row));
    self->work = PyMem_Calloc((size_t)K, sizeof(Row));
    self->behind = PyMem_Calloc((size_t)K, sizeof(Row));
    self->slacks = PyMem_Calloc((size_t)K, sizeof(double));
    self->found = PyMem_Calloc((size_t)self->cap, sizeof(Cand));
    self->scores = PyMem_Calloc((size_t)self->cap + 7, sizeof(double));
    self->fresh = PyMem_Calloc((size_t)K + 1, sizeof(Cand));
    self->meeting = PyMem_Calloc((size_t)self->cap, sizeof(Meeting));
    if (!self->table || !self->ex || !self->ey || !self->acc || !self->rows || !self->work ||
        !self->behind || !self->slacks || !self->scores || !self->found || !self->fresh ||
        !self->meeting) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* The lattices of a step, each (x0, y0, step, k, inv_s2, off, n, last0, last1, rows, cols,
   padded): shared by the unicycle's Step and the single integrator's PointStep. */
static int parse_lattices(Step *self, PyObject *lattices) {
    if (!PyList_Check(lattices)) {
        PyErr_SetString(PyExc_TypeError, "lattices is a list");
        return -1;
    }
    self->n_lat = (int)PyList_GET_SIZE(lattices);
    self->lat = PyMem_Calloc((size_t)self->n_lat + 1, sizeof(Lattice));
    if (!self->lat) {
        PyErr_NoMemory();
        return -1;
    }
    self->nmax = 1;
    for (int p = 0; p < self->n_lat; p++) {
        /* (x0, y0, step, k, inv_s2, off, n, last0, last1, rows, cols, padded) */
        Lattice *L = &self->lat[p];
        PyObject *grid;
        if (!PyArg_ParseTuple(PyList_GET_ITEM(lattices, p), "dddddnnnnnnO", &L->x0, &L->y0,
                              &L->step, &L->k, &L->inv_s2, &L->off, &L->n, &L->last0, &L->last1,
                              &L->rows, &L->cols, &grid))
            return -1;
        if (L->n != 2 * L->off + 1 || L->cols < 3 * L->n || L->rows < L->n) {
            PyErr_SetString(PyExc_ValueError, "a lattice's window does not fit its grid");
            return -1;
        }
        L->c1 = exp(L->k * L->step * L->step);
        L->c2 = L->c1 * L->c1;
        L->padded = copy_buffer(grid, "d", L->rows * L->cols, "padded");
        if (L->padded == NULL) return -1;
        if (L->n > self->nmax) self->nmax = (int)L->n;
    }
    return 0;
}

static int step_init(Step *self, PyObject *args, PyObject *kwds) {
    PyObject *lattices, *sectors, *cuts;
    double params[12];
    static char *names[] = {"lattices", "sectors", "cuts",  "bias",        "alpha",
                            "alpha_level", "level", "recovery", "hold", "front_level",
                            "creep",    "w0",      "w1",    "iw0",         "iw1", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOdddddddddddd", names, &lattices, &sectors,
                                     &cuts, &params[0], &params[1], &params[2], &params[3],
                                     &params[4], &params[9], &params[10], &params[11], &params[5],
                                     &params[6], &params[7], &params[8]))
        return -1;
    if (self->lat != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "a Step is built once");
        return -1;
    }
    self->bias = params[0], self->alpha = params[1], self->alpha_level = params[2];
    self->level = params[3], self->recovery = params[4], self->hold = params[9] != 0.0;
    self->front_level = params[10], self->creep = params[11];
    self->w0 = params[5], self->w1 = params[6], self->iw0 = params[7], self->iw1 = params[8];
    if (!PyList_Check(sectors) || !PyList_Check(cuts)) {
        PyErr_SetString(PyExc_TypeError, "sectors and cuts are lists");
        return -1;
    }
    self->n_sec = (int)PyList_GET_SIZE(sectors);
    self->n_cuts = (int)PyList_GET_SIZE(cuts);
    if (self->n_sec < 1) {
        PyErr_SetString(PyExc_ValueError, "no sector");
        return -1;
    }
    if (parse_lattices(self, lattices) < 0) return -1;
    self->sec = PyMem_Calloc((size_t)self->n_sec, sizeof(Sector));
    self->cuts = PyMem_Calloc((size_t)self->n_cuts + 1, sizeof(double));
    if (!self->sec || !self->cuts) {
        PyErr_NoMemory();
        return -1;
    }
    for (int p = 0; p < self->n_cuts; p++) {
        self->cuts[p] = PyFloat_AsDouble(PyList_GET_ITEM(cuts, p));
        if (PyErr_Occurred()) return -1;
    }
    self->kmax = 1;
    for (int p = 0; p < self->n_sec; p++) {
        /* (k, ahead, rims_x, rims_y, rear) */
        Sector *S = &self->sec[p];
        PyObject *ahead, *rx, *ry, *rear;
        if (!PyArg_ParseTuple(PyList_GET_ITEM(sectors, p), "iOOOO", &S->k, &ahead, &rx, &ry,
                              &rear))
            return -1;
        if (S->k < 1) {
            PyErr_SetString(PyExc_ValueError, "a sector without points");
            return -1;
        }
        S->ahead = copy_buffer(ahead, "d", S->k, "ahead");
        S->rx = S->ahead ? copy_buffer(rx, "d", S->k, "rims x") : NULL;
        S->ry = S->rx ? copy_buffer(ry, "d", S->k, "rims y") : NULL;
        S->rear = S->ry ? copy_buffer(rear, "B", S->k, "rear") : NULL;
        if (S->rear == NULL) return -1;
        if (S->k > self->kmax) self->kmax = S->k;
        for (int q = 0; q < S->k; q++)
            if (S->rear[q] == REAR) self->has_rear = 1;
    }
    return alloc_workspace(self, self->kmax);
}

/* The rows (c0, c1, h - bias) at every point of the sector in use at (x, y, th). */
static const Sector *fill_table(Step *self, double x, double y, double th) {
    const Sector *S = sector_at(self, th);
    double cs = cos(th), sn = sin(th);
    memset(self->table, 0, sizeof(double) * 3 * (size_t)S->k);
    for (int p = 0; p < self->n_lat; p++) lattice_rows(self, &self->lat[p], S, x, y, cs, sn);
    return S;
}

/* 1 with the exception set if __init__ never succeeded (Step.__new__ alone, or a failed init). */
static int not_built(const Step *self) {
    if (self->sec == NULL || self->n_sec < 1 || self->rows == NULL || self->meeting == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "this Step was not built");
        return 1;
    }
    return 0;
}

/* The call's `want` numbers into v, a state (x, y, heading) first, which must be finite; -1 with
 * the exception set if they are not that. */
static int read_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, double *v,
                     const char *usage) {
    if (nargs != want) {
        PyErr_SetString(PyExc_TypeError, usage);
        return -1;
    }
    for (Py_ssize_t p = 0; p < want; p++) {
        v[p] = PyFloat_AsDouble(args[p]);
        if (v[p] == -1.0 && PyErr_Occurred()) return -1;
    }
    if (!(isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]))) {
        PyErr_SetString(PyExc_ValueError, "the state must be finite");
        return -1;
    }
    return 0;
}

/* rows(x, y, heading) -> (c0, c1, h - bias, ...) of every point in use (tests). */
static PyObject *step_rows(Step *self, PyObject *const *args, Py_ssize_t nargs) {
    double v[3];
    if (not_built(self) || read_args(args, nargs, 3, v, "rows(x, y, heading)") < 0) return NULL;
    const Sector *S = fill_table(self, v[0], v[1], v[2]);
    PyObject *out = PyTuple_New(3 * S->k);
    if (out == NULL) return NULL;
    for (int p = 0; p < 3 * S->k; p++) {
        PyObject *f = PyFloat_FromDouble(self->table[p]);
        if (f == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, p, f);
    }
    return out;
}

/* SafetyFilter._solve_binding: the QP on rows that bind somewhere in the box. */
static Solved solve_binding(Step *self, const Row *rows, int nr, double l0, double l1, double h0,
                            double h1, double n0, double n1) {
    if (nr == 0) {
        double u0 = n0 < l0 ? l0 : n0 > h0 ? h0 : n0;
        double u1 = n1 < l1 ? l1 : n1 > h1 ? h1 : n1;
        return (Solved){u0, u1, 0.0, 0, 1};
    }
    if (nr == 1) {
        One o = solve2(rows[0].c0, rows[0].c1, rows[0].d, l0, l1, h0, h1, n0, n1, self->iw0,
                       self->iw1);
        double short_ = rows[0].d - o.g;
        return (Solved){o.u0, o.u1, short_ > 0.0 ? short_ : 0.0, o.active, o.feasible};
    }
    return solve_polygon(self, rows, nr, l0, l1, h0, h1, n0, n1);
}

/* step(x, y, heading, l0, l1, h0, h1, n0, n1) -> (u0, u1, violation, active, feasible, low):
 * SafetyFilter._footprint_step. */
static PyObject *step_step(Step *self, PyObject *const *args, Py_ssize_t nargs) {
    double v[9];
    const char *usage = "step(x, y, heading, l0, l1, h0, h1, n0, n1)";
    if (not_built(self) || read_args(args, nargs, 9, v, usage) < 0) return NULL;
    double l0 = v[3], l1 = v[4], h0 = v[5], h1 = v[6], n0 = v[7], n1 = v[8];
    const Sector *S = fill_table(self, v[0], v[1], v[2]);
    double bias = self->bias, alpha = self->alpha, alpha_level = self->alpha_level;
    double level = self->level, recovery = self->recovery, front = self->front_level;
    double creep = self->creep;
    int hold = self->hold;
    double u0 = n0 < l0 ? l0 : n0 > h0 ? h0 : n0;
    double u1 = n1 < l1 ? l1 : n1 > h1 ? h1 : n1;
    double low = INFINITY;
    int nr = 0, nb = 0, meets = 1, meets_behind = 1;
    Row *rows = self->rows, *behind = self->behind;
    for (int p = 0; p < S->k; p++) {
        double c0 = self->table[3 * p], c1 = self->table[3 * p + 1], h = self->table[3 * p + 2];
        int rear = S->rear[p] == REAR;
        h += bias;
        if (h < low) low = h;
        if (rear && !(c0 > 0.0)) continue; /* a rear point guards reversing only */
        double d;
        if (S->rear[p] == FRONT) { /* the own front rim guards driving forward, at h >= 0 */
            if (!(c0 < 0.0) || h < 0.0) continue;
            d = (h >= front ? self->alpha * (front - h) : 0.0) - HOLD_SLACK;
        } else if (hold) { /* SafetyFilter._hold_d */
            d = h >= level ? alpha_level - alpha * h : 0.0;
            if (creep > 0.0 && h > 0.0) {
                double allowed = fmin(creep * fabs(c0), alpha * h);
                if (-allowed < d) d = -allowed;
            }
            d -= HOLD_SLACK;
        } else {
            d = h >= level ? alpha_level - alpha * h : recovery * (level - h);
            if (rear && d > 0.0) d = 0.0;
        }
        if ((c0 >= 0 ? c0 * l0 : c0 * h0) + (c1 >= 0 ? c1 * l1 : c1 * h1) < d) {
            rows[nr++] = (Row){c0, c1, d};
            int ok = c0 * u0 + c1 * u1 - d >= 0.0;
            if (!ok) meets = 0;
            if (rear) {
                behind[nb++] = (Row){c0, c1, d};
                if (!ok) meets_behind = 0;
            }
        }
    }
    Solved out;
    int has_rear = self->has_rear;
    if (meets || (hold && meets_behind && (has_rear ? u0 <= 0.0 : u0 == 0.0))) {
        out = (Solved){u0, u1, 0.0, 0, 1};
    } else {
        out = solve_binding(self, rows, nr, l0, l1, h0, h1, n0, n1);
        /* or the inputs that do not drive forward: v <= 0 under the rear rows, or, with no rear
         * points, v = 0 under no row */
        double still = h0 < 0.0 ? h0 : 0.0;
        double slowest = has_rear ? l0 : still;
        if (hold && l0 <= still && (has_rear || still == 0.0)) {
            Solved b = solve_binding(self, behind, nb, slowest, l1, still, h1, n0, n1);
            double w0 = self->w0, w1 = self->w1;
            if (b.feasible &&
                (!out.feasible || w0 * (b.u0 - n0) * (b.u0 - n0) + w1 * (b.u1 - n1) * (b.u1 - n1) <
                                      w0 * (out.u0 - n0) * (out.u0 - n0) +
                                          w1 * (out.u1 - n1) * (out.u1 - n1))) {
                out = b;
                out.active = 1, out.feasible = 1;
            }
        }
    }
    return Py_BuildValue("(dddOOd)", out.u0, out.u1, out.violation,
                         out.active ? Py_True : Py_False, out.feasible ? Py_True : Py_False, low);
}

/* ---------------------------------------------------------------------------------------------
 * The planar single integrator's step (PointStep): xdot = u, h read at points p_k = x + o_k, so
 * each row is c_k = grad h(p_k) (B_k = I, a_k = 0) and d_k from h(p_k) alone. It is
 * casl.filter.points._PointRows.step in Python: casl.local_kernel._Lattice.add at the points,
 * the rows, then casl.filter.qp._solve_two, then (with dt) _PointRows.held. A PointStep is a
 * Step object with its own constructor (point_init): its one "sector" holds the points' offsets
 * as rims (ahead 0), and the solvers are Step's.
 */

/* Add one lattice's (dh/dx, dh/dy, h - bias) at the points x + o_k to self->table. */
static void point_sums(Step *self, const Lattice *L, const Sector *S, double x, double y) {
    Py_ssize_t n = L->n;
    double fi = py_floordiv(x - L->x0, L->step) - (double)L->off;
    double fj = py_floordiv(y - L->y0, L->step) - (double)L->off;
    if (!(-n < fi && fi < (double)(L->last0 - n) && -n < fj && fj < (double)(L->last1 - n)))
        return;
    Py_ssize_t i = (Py_ssize_t)fi, j = (Py_ssize_t)fj;
    double wx0 = L->x0 + L->step * (double)i, wy0 = L->y0 + L->step * (double)j;
    const double *block = L->padded + (i + n) * L->cols + 3 * (j + n);
    double g = L->inv_s2;
    double *ex = self->ex, *ey = self->ey, *acc = self->acc;
    for (int p0 = 0; p0 < S->k; p0 += GROUP) {
        int count = S->k - p0 < GROUP ? S->k - p0 : GROUP;
        for (int t = 0; t < count; t++) {
            double px = x + S->rx[p0 + t], py = y + S->ry[p0 + t];
            factors(ex + t * n, n, L->step, L->k, L->c1, L->c2, px - wx0);
            factors(ey + t * n, n, L->step, L->k, L->c1, L->c2, py - wy0);
        }
        window_sums(acc, ex, block, n, L->cols, count);
        for (int t = 0; t < count; t++) {
            int p = p0 + t;
            const double *at = acc + t * 3 * n, *et = ey + t * n;
            double h = 0.0, tx = 0.0, ty = 0.0;
            for (Py_ssize_t q = 0; q < n; q++) {
                h += et[q] * at[3 * q];
                tx += et[q] * at[3 * q + 1];
                ty += et[q] * at[3 * q + 2];
            }
            double px = x + S->rx[p], py = y + S->ry[p];
            double *row = self->table + 3 * p;
            row[0] += (tx - px * h) * g; /* grad h = (t - p h) / sigma^2 */
            row[1] += (ty - py * h) * g;
            row[2] += h;
        }
    }
}

/* The table (dh/dx, dh/dy, h - bias) at every point at (x, y). */
static const Sector *point_table(Step *self, double x, double y) {
    const Sector *S = &self->sec[0];
    memset(self->table, 0, sizeof(double) * 3 * (size_t)S->k);
    for (int p = 0; p < self->n_lat; p++) point_sums(self, &self->lat[p], S, x, y);
    return S;
}

/* The call's `want` numbers into v, a position (x, y) first, which must be finite. */
static int read_point_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, double *v,
                           const char *usage) {
    if (nargs != want) {
        PyErr_SetString(PyExc_TypeError, usage);
        return -1;
    }
    for (Py_ssize_t p = 0; p < want; p++) {
        v[p] = PyFloat_AsDouble(args[p]);
        if (v[p] == -1.0 && PyErr_Occurred()) return -1;
    }
    if (!(isfinite(v[0]) && isfinite(v[1]))) {
        PyErr_SetString(PyExc_ValueError, "the state must be finite");
        return -1;
    }
    return 0;
}

/* rows(x, y) -> (dh/dx, dh/dy, h - bias, ...) at every point (tests). */
static PyObject *point_rows(Step *self, PyObject *const *args, Py_ssize_t nargs) {
    double v[2];
    if (not_built(self) || read_point_args(args, nargs, 2, v, "rows(x, y)") < 0) return NULL;
    const Sector *S = point_table(self, v[0], v[1]);
    PyObject *out = PyTuple_New(3 * S->k);
    if (out == NULL) return NULL;
    for (int p = 0; p < 3 * S->k; p++) {
        PyObject *f = PyFloat_FromDouble(self->table[p]);
        if (f == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, p, f);
    }
    return out;
}

/* _PointRows.held: whether (u0, u1) had to be cut to the largest fraction s of it (by
 * bisection from [0, 1]) that keeps h(x + s dt u + o_k) >= floors_k (self->behind[k].d) at every
 * point. */
enum { SAMPLED_BISECTIONS = 12 }; /* casl.filter.config.SAMPLED_BISECTIONS */

static int held_keeps(Step *self, double x, double y, double s, double dt, double u0,
                      double u1) {
    const Sector *S = point_table(self, x + s * dt * u0, y + s * dt * u1);
    for (int p = 0; p < S->k; p++)
        if (!(self->table[3 * p + 2] + self->bias >= self->behind[p].d)) return 0;
    return 1;
}

static int held_step(Step *self, double x, double y, double dt, double *u0, double *u1) {
    if (held_keeps(self, x, y, 1.0, dt, *u0, *u1)) return 0;
    double lo = 0.0, hi = 1.0;
    for (int q = 0; q < SAMPLED_BISECTIONS; q++) {
        double mid = 0.5 * (lo + hi);
        if (held_keeps(self, x, y, mid, dt, *u0, *u1))
            lo = mid;
        else
            hi = mid;
    }
    *u0 = lo * *u0, *u1 = lo * *u1;
    return 1;
}

/* step(x, y, l0, l1, h0, h1, n0, n1, dt) -> (u0, u1, violation, active, feasible, low):
 * _PointRows.step; dt 0: no sampled-data check (FilterConfig.dt None). */
static PyObject *point_step(Step *self, PyObject *const *args, Py_ssize_t nargs) {
    double v[9];
    const char *usage = "step(x, y, l0, l1, h0, h1, n0, n1, dt)";
    if (not_built(self) || read_point_args(args, nargs, 9, v, usage) < 0) return NULL;
    double l0 = v[2], l1 = v[3], h0 = v[4], h1 = v[5], n0 = v[6], n1 = v[7], dt = v[8];
    const Sector *S = point_table(self, v[0], v[1]);
    double bias = self->bias, alpha = self->alpha, level = self->level;
    double recovery = self->recovery;
    double u0 = n0 < l0 ? l0 : n0 > h0 ? h0 : n0;
    double u1 = n1 < l1 ? l1 : n1 > h1 ? h1 : n1;
    double low = INFINITY;
    int nr = 0, meets = 1;
    Row *rows = self->rows;
    for (int p = 0; p < S->k; p++) {
        double c0 = self->table[3 * p], c1 = self->table[3 * p + 1];
        double h = self->table[3 * p + 2] + bias;
        if (h < low) low = h;
        double d;
        if (self->hold) {
            double s = level - h;
            d = alpha * (s < 0.0 ? s : 0.0) - HOLD_SLACK;
        } else {
            d = (h >= level ? alpha : recovery) * (level - h);
        }
        if (!(c0 * u0 + c1 * u1 - d >= 0.0)) meets = 0;
        if ((c0 >= 0 ? c0 * l0 : c0 * h0) + (c1 >= 0 ? c1 * l1 : c1 * h1) < d)
            rows[nr++] = (Row){c0, c1, d};
        self->behind[p].d = h + dt * (d < 0.0 ? d : 0.0); /* the sampled check's floor */
    }
    Solved out = meets ? (Solved){u0, u1, 0.0, 0, 1}
                       : solve_binding(self, rows, nr, l0, l1, h0, h1, n0, n1);
    if (dt > 0.0 && held_step(self, v[0], v[1], dt, &out.u0, &out.u1)) out.active = 1;
    return Py_BuildValue("(dddOOd)", out.u0, out.u1, out.violation,
                         out.active ? Py_True : Py_False, out.feasible ? Py_True : Py_False, low);
}

static PyMethodDef step_methods[] = {
    {"step", (PyCFunction)(void (*)(void))step_step, METH_FASTCALL,
     "step(x, y, heading, l0, l1, h0, h1, n0, n1) -> (u0, u1, violation, active, feasible, "
     "least h): one filter step (SafetyFilter._footprint_step)."},
    {"rows", (PyCFunction)(void (*)(void))step_rows, METH_FASTCALL,
     "rows(x, y, heading) -> (c0, c1, h - bias) of each barrier point in use, flat."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject StepType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "casl.filter._step.Step",
    .tp_doc = "The unicycle filter's step on a lattice model, compiled (casl.filter.compiled).",
    .tp_basicsize = sizeof(Step),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)step_init,
    .tp_dealloc = (destructor)step_dealloc,
    .tp_methods = step_methods,
};

/* Each lattice's numbers into self->lat (as step_init reads them): 0, or -1 with the exception
 * set. */

/* PointStep(lattices, k, offsets_x, offsets_y, bias, alpha, level, recovery, hold, w0, w1, iw0,
 * iw1): the barrier points' k offsets become one sector's rims (ahead 0, no rear point, no
 * cuts), and the scratch space is step_init's. */
static int point_init(Step *self, PyObject *args, PyObject *kwds) {
    PyObject *lattices, *ox, *oy;
    int k;
    double hold;
    static char *names[] = {"lattices", "k",  "offsets_x", "offsets_y", "bias", "alpha", "level",
                            "recovery", "hold", "w0",      "w1",        "iw0",  "iw1",   NULL};
    if (self->lat != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "a PointStep is built once");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OiOOddddddddd", names, &lattices, &k, &ox, &oy,
                                     &self->bias, &self->alpha, &self->level, &self->recovery,
                                     &hold, &self->w0, &self->w1, &self->iw0, &self->iw1))
        return -1;
    if (k < 1) {
        PyErr_SetString(PyExc_ValueError, "no barrier point");
        return -1;
    }
    self->hold = hold != 0.0;
    self->alpha_level = self->alpha * self->level;
    if (parse_lattices(self, lattices) < 0) return -1;
    self->n_sec = 1, self->n_cuts = 0;
    self->sec = PyMem_Calloc(1, sizeof(Sector));
    self->cuts = PyMem_Calloc(1, sizeof(double));
    if (!self->sec || !self->cuts) {
        PyErr_NoMemory();
        return -1;
    }
    Sector *S = &self->sec[0];
    S->k = k;
    S->ahead = PyMem_Calloc((size_t)k, sizeof(double));
    S->rear = PyMem_Calloc((size_t)k, 1);
    if (!S->ahead || !S->rear) {
        PyErr_NoMemory();
        return -1;
    }
    S->rx = copy_buffer(ox, "d", k, "offsets x");
    S->ry = S->rx ? copy_buffer(oy, "d", k, "offsets y") : NULL;
    if (S->ry == NULL) return -1;
    self->kmax = k;
    return alloc_workspace(self, k);
}

static PyMethodDef point_methods[] = {
    {"step", (PyCFunction)(void (*)(void))point_step, METH_FASTCALL,
     "step(x, y, l0, l1, h0, h1, n0, n1, dt) -> (u0, u1, violation, active, feasible, least h): "
     "one filter step of the planar single integrator (casl.filter.points); dt 0: no "
     "sampled-data check."},
    {"rows", (PyCFunction)(void (*)(void))point_rows, METH_FASTCALL,
     "rows(x, y) -> (dh/dx, dh/dy, h - bias) at each barrier point, flat."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PointStepType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "casl.filter._step.PointStep",
    .tp_doc = "The planar single integrator's filter step on a lattice model, compiled "
              "(casl.filter.compiled).",
    .tp_basicsize = sizeof(Step),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)point_init,
    .tp_dealloc = (destructor)step_dealloc,
    .tp_methods = point_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "_step",
    .m_doc = "The unicycle filter's step compiled (casl.filter.compiled builds it).",
    .m_size = -1,
};

PyMODINIT_FUNC PyInit__step(void) {
    if (PyType_Ready(&StepType) < 0 || PyType_Ready(&PointStepType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&StepType);
    if (PyModule_AddObject(m, "Step", (PyObject *)&StepType) < 0) {
        Py_DECREF(&StepType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&PointStepType);
    if (PyModule_AddObject(m, "PointStep", (PyObject *)&PointStepType) < 0) {
        Py_DECREF(&PointStepType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
