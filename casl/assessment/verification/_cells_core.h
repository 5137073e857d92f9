/* The verification's per-cell arithmetic (casl/verification/_cells_core.c): plain C, no Python
 * API. casl/verification/_cells.pyx checks the caller's arrays (typed memoryviews: dtype,
 * dimensions, C order; then the sizes and indices below) and calls these with the interpreter's
 * lock released, so the verification's threads run them side by side.
 *
 * Every array is the caller's, C-contiguous: float64 unless said otherwise (the screen's float32,
 * indices int64, flags uint8). n cells, k barrier points, u candidate inputs, m tried inputs. */
#ifndef CASL_CELLS_CORE_H
#define CASL_CELLS_CORE_H

#include <stddef.h>
#include <stdint.h>

/* The fields of a cell's Taylor data, (CELLS_N_OUT, n, k) in expand's output, and their names in
 * casl.verification.bounds._Cells (then h's range, low and high): the one place their order is
 * written. _cells.FIELDS reads the names from here (cells_field_names). */
#define CELLS_TAYLOR(X)                                                                         \
    X(HC, hc) X(GE, ge) X(GP, gp) X(GX, gx) X(GY, gy) X(HEP, hep) X(HPP, hpp) X(HEX, hex_)      \
    X(HEY, hey) X(HPX, hpx) X(HPY, hpy) X(EH, eh) X(EG, eg) X(EHH, eH) X(MM, m) X(TT, t)        \
    X(GG, g) X(HLO, hlo) X(HHI, hhi)
#define CELLS_FIELD_ENUM(field, name) field,
enum { CELLS_TAYLOR(CELLS_FIELD_ENUM) CELLS_N_OUT };
#undef CELLS_FIELD_ENUM
extern const char *const cells_field_names[CELLS_N_OUT];

enum { CELLS_SCREEN_TERMS = 4 }; /* bounds._screen's coefficients per (cell, point) */
enum { CELLS_MOST_TRIES = 8 };   /* the most candidates screen keeps per cell (classify.TRIES) */
enum { CELLS_MOST_ROWS = 8 };    /* the most rows a violation is sought with (VIOLATION_ROWS) */
/* What the functions that can fail return. */
enum { CELLS_OK = 0, CELLS_OFF_GRID = 1, CELLS_NO_MEMORY = -1 };
/* The statuses classify writes (compiled.py maps them to casl.verification.config's by name). */
enum { CELLS_CERTIFIED, CELLS_VIOLATED, CELLS_UNKNOWN, CELLS_OUTSIDE };

/* The floor pack (casl.verification.floor._Pack): each field's row of nodes (node = a cols + b
 * for the floor's square a, b; fewer than 2^31 nodes), and the grid. */
typedef struct {
    const double *h, *gx, *gy, *hxx, *hxy, *hyy, *third, *m, *t;
    ptrdiff_t rows, cols;
    double x0, y0, f;
} cells_floor;

/* The barrier points: look-ahead ahead (k,), rims (k, 2), learned and rear flags (k,). */
typedef struct {
    const double *ahead, *rims;
    const unsigned char *learned, *rear;
    ptrdiff_t k;
} cells_points;

/* The filter's rule: its level and gains (mode 0 one gain, alpha; 1 the gain of the centre's side
 * of the level; 2 the smaller of the two gains' bounds), its box of inputs u_min, u_max (2,) and
 * the candidate inputs (u, 2). */
typedef struct {
    double level, alpha, recovery;
    int mode;
    const double *u_min, *u_max, *candidates;
    ptrdiff_t u;
} cells_rule;

/* The Taylor data and range of h at every (cell, point) of the cells lo (n, 3) (cos, sin: their
 * middle heading's) into out (CELLS_N_OUT, n, k), and into terms (n, k, 4), float32, the screen's
 * coefficients (phi: alpha above the level, below under it). CELLS_OFF_GRID for a point off the
 * floor's grid. */
int cells_expand(const cells_floor *fl, const cells_points *p, const double *lo, const double *cos,
                 const double *sin, ptrdiff_t n, double side, double dth, double tail,
                 double level, double alpha, double below, double *out, float *terms);

/* For the cells rows (nb) of expand's terms (k points each), with their exemptions exempt (nb,
 * k), the candidates' inputs v, omega (u,) and the points' spread and lift (k, u), all float32:
 * each cell's m best candidates into best (nb, m) (bounds._screen, then bounds._best). */
int cells_screen(const float *terms, ptrdiff_t k, const int64_t *rows, ptrdiff_t nb,
                 const float *exempt, const float *v, const float *omega, const float *spread,
                 const float *lift, ptrdiff_t u, int64_t *best, ptrdiff_t m);

/* For each band cell b (rows[b] its row of expand's data X (CELLS_N_OUT, n, k)), with h's lower
 * bounds hlo (nb, k), its m tried inputs tries (nb, m) and the rows needing no bound by_input (k,
 * u) and by_cell (nb, k), float32: whether some tried input's row bounds are >= 0 at every point
 * (ok[b]), and whether some tried input's rows at the centre are (near[b]). */
int cells_bounded(const double *X, ptrdiff_t n, ptrdiff_t k, const int64_t *rows, ptrdiff_t nb,
                  const double *hlo, const int64_t *tries, ptrdiff_t m, const cells_rule *r,
                  const float *by_input, const float *by_cell, const double *ahead, double side,
                  double dth, unsigned char *ok, unsigned char *near);

/* classify._violated at the cells rows (nb) of expand's data X (their centre states' heading
 * cos, sin (nb,)): out[b] = 1 where the centre is provably in S and no input of the box meets
 * its rows, each relaxed by its Taylor error (a rear row whose use is in doubt dropped), of which
 * the `most` (<= CELLS_MOST_ROWS) tightest (a relaxation: fewer rows, still infeasible, is a
 * proof). */
void cells_violated(const double *X, ptrdiff_t n, const int64_t *rows, ptrdiff_t nb,
                    const double *cos, const double *sin, const cells_points *p,
                    const cells_rule *r, int most, unsigned char *out);

/* rows.feasible_rows for n states of k <= CELLS_MOST_ROWS rows each (c (n, k, 2), d and used
 * (n, k)) in the box u_min, u_max (2,), as the violation search tests them. */
void cells_feasible_rows(const double *c, const double *d, const unsigned char *used, ptrdiff_t n,
                         ptrdiff_t k, const double *u_min, const double *u_max,
                         unsigned char *out);

/* classify._classify's use of the squares' bounds: h's range at each point of cell i (X's HLO,
 * HHI, updated in place) narrowed by the row rest[i] of tight (rows, k): the upper bound at a
 * learned point, the lower elsewhere; that row then set to the narrowed bound it holds.
 * verdict[i]: 1 outside (some learned point's h below the level over the whole cell), 2
 * stopping serves (every other point's h at least the level), else 0 (the band). */
void cells_tighten(double *X, ptrdiff_t n, ptrdiff_t k, double *tight, const int64_t *rest,
                   const unsigned char *learned, double level, unsigned char *verdict);

/* floor._square_range's windows for the cells lo (n, 3) of one heading sector (cmin ... smax
 * (n,): the range of each cell's heading's cosine and sine): each point's box [lo + ahead (cmin,
 * smin) + rim, lo + side + ahead (cmax, smax) + rim], as the first square it touches (a0, b0:
 * (n, k)) and the most squares any cell's box spans, per point (wa, wb: (k,)). The same
 * operations as numpy's, in its order. CELLS_OFF_GRID for a box starting off the floor. */
int cells_starts(const double *lo, const double *cmin, const double *cmax, const double *smin,
                 const double *smax, ptrdiff_t n, double side, const double *ahead,
                 const double *rims, ptrdiff_t k, double x0, double y0, double f, ptrdiff_t rows,
                 ptrdiff_t cols, int64_t *a0, int64_t *b0, int64_t *wa, int64_t *wb);

/* floor._square_range's reading of the floor's squares: for each cell i and point j, over the
 * squares [a0, a0 + wa[j]) x [b0, b0 + wb[j]) (a0 = a0[i, j], b0 likewise, each on the floor;
 * wa, wb >= 1; past the floor's last row or column its edge, as scipy.ndimage's "nearest" mode
 * repeats it), the largest hhi at a learned point, else the least hlo, into out[i, j]. hlo, hhi:
 * (rows, cols). Exact (extremes round nothing), so the same values as the running extremes
 * floor._running computes for the whole floor, without them. */
void cells_windows(const double *hlo, const double *hhi, ptrdiff_t rows, ptrdiff_t cols,
                   const int64_t *a0, const int64_t *b0, const int64_t *wa, const int64_t *wb,
                   const unsigned char *learned, ptrdiff_t n, ptrdiff_t k, double *out);

/* classify._classify's cells past the squares' bounds, each from start to end while its data
 * stays in the cache: expand, tighten (tight's row rest[i] narrowed), then for the band the screen
 * (screen = 1: best[i] written; 0: read), the tried inputs' bounds (bounded) and, where no tried
 * input's rows hold even at the centre, the violation search (violated). The same functions as
 * the separate steps, on one cell's data at a time; v, omega, spread, by_input, by_cell as in
 * cells_screen and cells_bounded. status[i]: CELLS_CERTIFIED ... CELLS_OUTSIDE. CELLS_OFF_GRID
 * for a point off the floor. */
int cells_classify(const cells_floor *fl, const cells_points *p, const cells_rule *r,
                   const double *lo, const double *cos, const double *sin, ptrdiff_t n,
                   double side, double dth, double tail, double *tight, const int64_t *rest,
                   const float *v, const float *omega, const float *spread, const float *by_input,
                   const float *by_cell, int64_t *best, ptrdiff_t m, int screen, int most,
                   unsigned char *status);

#endif
