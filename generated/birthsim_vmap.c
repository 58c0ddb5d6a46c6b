/*
 * birthsim valve-map lookup: see birthsim_vmap.h.  No state, no allocation; thread safe.
 */
#include <math.h>

#include "birthsim_vmap.h"

#define H(name) map[BIRTHSIM_VMAP_H_##name]

int birthsim_vmap_check(const double *map) {
    const double lim[4] = {BIRTHSIM_VMAP_U_MAX, BIRTHSIM_VMAP_P_MAX, BIRTHSIM_VMAP_S_MAX, BIRTHSIM_VMAP_P_MAX};
    const double n[4] = {H(N_U), H(N_P), H(N_S), H(N_PI)};
    const double mode[4] = {H(MODE_U), H(MODE_P), H(MODE_S), H(MODE_PI)};
    int i;
    if (!map || H(VERSION) != BIRTHSIM_VMAP_VERSION) return 1;
    for (i = 0; i < 4; ++i) {
        if (!(n[i] >= 2.0 && n[i] <= lim[i]) || n[i] != floor(n[i])) return 1;
        if (mode[i] != BIRTHSIM_VMAP_LOOKUP_UNIFORM && mode[i] != BIRTHSIM_VMAP_LOOKUP_BINARY) return 1;
    }
    return 0;
}

/*
 * The kernels, specialised, and bit for bit the general lookup they replace (kept as
 * tests/data/vmap_kernel_main.c, which tests/test_fast_paths.py holds them to):
 *
 * - the same arithmetic in the same order: casadi_low's cell, the weight
 *   a = (x - g[j]) / (g[j + 1] - g[j]), the corners accumulated from r = 0 in the order
 *   (0,0), (1,0), (0,1), (1,1) (r = 0 first: 0 + (-0) is +0, kept as it was);
 * - written out per valve with the grid's lookup mode a compile-time constant where the
 *   map declares it (header mode_*: LOOKUP_UNIFORM only when models/valve_data.py found
 *   the grid uniform), so a uniform grid's cell is one expression, no search, no branch on
 *   the mode; a non-uniform grid takes casadi_low's binary search;
 * - the inverse's three lookups on the pressure axis PI of one valve (q_max, q_min and
 *   the voltage table) share that axis's cell and weight: the same x, grid and formula,
 *   so the same numbers, computed once instead of three times;
 * - the clamps inline (vmap_max, vmap_min) instead of calls of fmax, fmin.
 */

/* fmax(x, y) and fmin(x, y) of C99 7.12.12 as x86-64 glibc computes them (maxsd, minsd): the
 * larger (smaller) of two numbers, the number if one is a NaN; of two equal values (+0 and
 * -0) the second.  y is a clamp bound. */
static inline double vmap_max(double x, double y) { return (x > y || y != y) ? x : y; }
static inline double vmap_min(double x, double y) { return (x < y || y != y) ? x : y; }
static inline double vmap_clamp(double x, double lo, double hi) { return vmap_min(vmap_max(x, lo), hi); }

/* casadi_low of modes 1 (exact: uniform grid) and 2 (binary search): the cell of x; inlined
 * with uniform a constant, the other mode's code drops out */
static inline long long vmap_cell(double x, const double *grid, long long ng, int uniform) {
    if (uniform) {
        double g0 = grid[0], dg = grid[ng - 1] - g0;
        long long ret = (long long)((x - g0) * (ng - 1) / dg);
        if (ret < 0) ret = 0;
        if (ret > ng - 2) ret = ng - 2;
        return ret;
    } else {
        long long start, stop, pivot;
        if (ng < 2 || x < grid[1]) return 0;
        if (x > grid[ng - 1]) return ng - 2;
        start = 0;
        stop = ng - 1;
        while (1) {
            pivot = (stop + start) / 2;
            if (x < grid[pivot]) {
                if (pivot == stop) return pivot;
                stop = pivot;
            } else {
                if (pivot == start) return pivot;
                start = pivot;
            }
        }
    }
}

/* the weight of x in cell j of grid g: casadi_interpn's (x - g[j]) / (g[j + 1] - g[j]) */
static inline double vmap_weight(double x, const double *g, long long j) { return (x - g[j]) / (g[j + 1] - g[j]); }

/* linear interpolation of v in cell j at weight a: casadi_interpn with ndim 1 */
static inline double vmap_linear(const double *v, long long j, double a) {
    double r = 0;
    r += (1 - a) * v[j];
    r += a * v[j + 1];
    return r;
}

/* bilinear interpolation from the corner c of the cell (row stride ld) at weights a0 (the fastest
 * axis) and a1: casadi_interpn with ndim 2, corners (0,0), (1,0), (0,1), (1,1) in that order */
static inline double vmap_bilinear(const double *c, long long ld, double a0, double a1) {
    double r = 0;
    r += ((1 - a0) * (1 - a1)) * c[0];
    r += (a0 * (1 - a1)) * c[1];
    r += ((1 - a0) * a1) * c[ld];
    r += (a0 * a1) * c[ld + 1];
    return r;
}

static inline double vmap_sign(double x) { return x < 0 ? -1 : x > 0 ? 1 : x; }

/* Fig. 5's flow of one valve at voltage u and pressure p, both clamped to the grid */
static inline double vmap_forward_one(const double *map, double u, double p, long long nU, long long nP,
                                      int uni_U, int uni_P) {
    const double *U = map + BIRTHSIM_VMAP_U, *P = map + BIRTHSIM_VMAP_P;
    long long jU, jP;
    u = vmap_clamp(u, H(U_LO), H(U_HI));
    p = vmap_clamp(p, H(P_LO), H(P_HI));
    jU = vmap_cell(u, U, nU, uni_U);
    jP = vmap_cell(p, P, nP, uni_P);
    return vmap_bilinear(map + BIRTHSIM_VMAP_Q + jU + jP * BIRTHSIM_VMAP_U_MAX, BIRTHSIM_VMAP_U_MAX,
                         vmap_weight(u, U, jU), vmap_weight(p, P, jP));
}

#define VMAP_FORWARD4(uni_U, uni_P)                                                  \
    do {                                                                             \
        const double q0 = vmap_forward_one(map, U[0], P[0], nU, nP, uni_U, uni_P);   \
        const double q1 = vmap_forward_one(map, U[1], P[1], nU, nP, uni_U, uni_P);   \
        const double q2 = vmap_forward_one(map, U[2], P[2], nU, nP, uni_U, uni_P);   \
        const double q3 = vmap_forward_one(map, U[3], P[3], nU, nP, uni_U, uni_P);   \
        if (q) { q[0] = q0; q[1] = q1; q[2] = q2; q[3] = q3; }                       \
    } while (0)

int birthsim_vmap_forward(const double **arg, double **res, long long *iw, double *w, int mem) {
    const double *map = arg[2], *U = arg[0], *P = arg[1];
    double *q = res[0];
    long long nU, nP;
    int uU, uP;
    (void)iw; (void)w; (void)mem;
    if (!U || !P || !map) return 1;
    nU = (long long)H(N_U);
    nP = (long long)H(N_P);
    uU = (int)H(MODE_U) == BIRTHSIM_VMAP_LOOKUP_UNIFORM;
    uP = (int)H(MODE_P) == BIRTHSIM_VMAP_LOOKUP_UNIFORM;
    if (uU && uP) VMAP_FORWARD4(1, 1);     /* the synthesized map's grids */
    else VMAP_FORWARD4(uU, uP);
    return 0;
}

/* the inverse of one valve: the voltage for the request q at pressure p and the flow q_sat the valve
 * delivers there (saturated); PI's cell and weight shared by its three lookups */
static inline void vmap_inverse_one(const double *map, double q, double p, long long nS, long long nPI,
                                    int uni_S, int uni_PI, double *u_out, double *qsat_out) {
    const double *S = map + BIRTHSIM_VMAP_S, *PI = map + BIRTHSIM_VMAP_PI;
    long long jP, jS;
    double aP, qmax, qmin, s, sigma;
    int fill, pos;
    p = vmap_clamp(p, H(PI_LO), H(PI_HI));
    jP = vmap_cell(p, PI, nPI, uni_PI);
    aP = vmap_weight(p, PI, jP);
    qmax = vmap_linear(map + BIRTHSIM_VMAP_QMAX, jP, aP);
    qmin = vmap_linear(map + BIRTHSIM_VMAP_QMIN, jP, aP);
    /* the request as a fraction of what the valve delivers that way, saturated to [-1, 1];
     * both branches evaluated and summed as CasADi's if_else does */
    fill = 0 <= q;
    s = (fill ? q / qmax : 0) + (!fill ? -(q / qmin) : 0);
    s = vmap_clamp(s, -1., 1.);
    pos = 0 <= s;
    sigma = vmap_sign(s) * sqrt(fabs(s));
    if (u_out) {
        jS = vmap_cell(sigma, S, nS, uni_S);
        *u_out = vmap_bilinear(map + BIRTHSIM_VMAP_INV + jS + jP * BIRTHSIM_VMAP_S_MAX, BIRTHSIM_VMAP_S_MAX,
                               vmap_weight(sigma, S, jS), aP);
    }
    if (qsat_out) *qsat_out = (pos ? s * qmax : 0) + (!pos ? -(s * qmin) : 0);
}

#define VMAP_INVERSE4(uni_S, uni_PI)                                                                 \
    do {                                                                                             \
        int i_;                                                                                      \
        for (i_ = 0; i_ < 4; ++i_)                                                                   \
            vmap_inverse_one(map, Q[i_], P[i_], nS, nPI, uni_S, uni_PI, u ? u + i_ : 0, qs ? qs + i_ : 0); \
    } while (0)

int birthsim_vmap_inverse(const double **arg, double **res, long long *iw, double *w, int mem) {
    const double *map = arg[2], *Q = arg[0], *P = arg[1];
    double *u = res[0], *qs = res[1];
    long long nS, nPI;
    int uS, uPI;
    (void)iw; (void)w; (void)mem;
    if (!Q || !P || !map) return 1;
    nS = (long long)H(N_S);
    nPI = (long long)H(N_PI);
    uS = (int)H(MODE_S) == BIRTHSIM_VMAP_LOOKUP_UNIFORM;
    uPI = (int)H(MODE_PI) == BIRTHSIM_VMAP_LOOKUP_UNIFORM;
    if (uS && uPI) VMAP_INVERSE4(1, 1);    /* the synthesized map's grids */
    else VMAP_INVERSE4(uS, uPI);
    return 0;
}

/* ---- what CasADi's external-function interface reads (the generator loads this file as a
 * library to declare the two kernels; the generated code then calls them by name) */
static const long long sp_4[3] = {4, 1, 1};
static const long long sp_map[3] = {BIRTHSIM_VMAP_N, 1, 1};

long long birthsim_vmap_forward_n_in(void) { return 3; }
long long birthsim_vmap_forward_n_out(void) { return 1; }
long long birthsim_vmap_inverse_n_in(void) { return 3; }
long long birthsim_vmap_inverse_n_out(void) { return 2; }
const long long *birthsim_vmap_forward_sparsity_in(long long i) { return i == 2 ? sp_map : sp_4; }
const long long *birthsim_vmap_forward_sparsity_out(long long i) { (void)i; return sp_4; }
const long long *birthsim_vmap_inverse_sparsity_in(long long i) { return i == 2 ? sp_map : sp_4; }
const long long *birthsim_vmap_inverse_sparsity_out(long long i) { (void)i; return sp_4; }
