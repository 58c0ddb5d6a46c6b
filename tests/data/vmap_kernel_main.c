/*
 * The valve-map kernels as they were before the specialised ones of codegen/c/birthsim_vmap.c
 * (main at d440e78), kept unchanged as the reference tests/test_fast_paths.py holds those to,
 * bit for bit.  Compiled by the test alone into a scratch library, with the library's flags.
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

/* casadi_low of modes 1 (exact: uniform grid) and 2 (binary search): the cell of x */
static long long vmap_low(double x, const double *grid, long long ng, int mode) {
    if (mode == BIRTHSIM_VMAP_LOOKUP_UNIFORM) {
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

/* linear interpolation of v on grid g (n points) at x: casadi_interpn with ndim 1 */
static double vmap_interp1(const double *g, long long n, int mode, const double *v, double x) {
    long long j = vmap_low(x, g, n, mode);
    double a = (x - g[j]) / (g[j + 1] - g[j]), r = 0;
    r += (1 - a) * v[j];
    r += a * v[j + 1];
    return r;
}

/* bilinear interpolation of v[i1 * ld + i0] on grids g0 (n0, fastest) x g1 (n1) at (x0, x1):
 * casadi_interpn with ndim 2, corners (0,0), (1,0), (0,1), (1,1) in that order */
static double vmap_interp2(const double *g0, long long n0, int mode0, const double *g1, long long n1, int mode1,
                           const double *v, long long ld, double x0, double x1) {
    long long j0 = vmap_low(x0, g0, n0, mode0), j1 = vmap_low(x1, g1, n1, mode1);
    double a0 = (x0 - g0[j0]) / (g0[j0 + 1] - g0[j0]), a1 = (x1 - g1[j1]) / (g1[j1 + 1] - g1[j1]), r = 0;
    const double *c = v + j0 + j1 * ld;
    r += ((1 - a0) * (1 - a1)) * c[0];
    r += (a0 * (1 - a1)) * c[1];
    r += ((1 - a0) * a1) * c[ld];
    r += (a0 * a1) * c[ld + 1];
    return r;
}

static double vmap_sign(double x) { return x < 0 ? -1 : x > 0 ? 1 : x; }

int birthsim_vmap_forward(const double **arg, double **res, long long *iw, double *w, int mem) {
    const double *map = arg[2];
    const long long nU = (long long)H(N_U), nP = (long long)H(N_P);
    const int mU = (int)H(MODE_U), mP = (int)H(MODE_P);
    int i;
    (void)iw; (void)w; (void)mem;
    if (!arg[0] || !arg[1] || !map) return 1;
    for (i = 0; i < 4; ++i) {
        double u = fmin(fmax(arg[0][i], H(U_LO)), H(U_HI)), p = fmin(fmax(arg[1][i], H(P_LO)), H(P_HI));
        double q = vmap_interp2(map + BIRTHSIM_VMAP_U, nU, mU, map + BIRTHSIM_VMAP_P, nP, mP,
                                map + BIRTHSIM_VMAP_Q, BIRTHSIM_VMAP_U_MAX, u, p);
        if (res[0]) res[0][i] = q;
    }
    return 0;
}

int birthsim_vmap_inverse(const double **arg, double **res, long long *iw, double *w, int mem) {
    const double *map = arg[2];
    const long long nS = (long long)H(N_S), nPI = (long long)H(N_PI);
    const int mS = (int)H(MODE_S), mPI = (int)H(MODE_PI);
    const double *PI = map + BIRTHSIM_VMAP_PI;
    int i;
    (void)iw; (void)w; (void)mem;
    if (!arg[0] || !arg[1] || !map) return 1;
    for (i = 0; i < 4; ++i) {
        const double q = arg[0][i], p = fmin(fmax(arg[1][i], H(PI_LO)), H(PI_HI));
        const double qmax = vmap_interp1(PI, nPI, mPI, map + BIRTHSIM_VMAP_QMAX, p);
        const double qmin = vmap_interp1(PI, nPI, mPI, map + BIRTHSIM_VMAP_QMIN, p);
        /* the request as a fraction of what the valve delivers that way, saturated to [-1, 1];
         * both branches evaluated and summed as CasADi's if_else does */
        const int fill = 0 <= q;
        double s = (fill ? q / qmax : 0) + (!fill ? -(q / qmin) : 0), sigma;
        int pos;
        s = fmin(fmax(s, -1.), 1.);
        pos = 0 <= s;
        sigma = vmap_sign(s) * sqrt(fabs(s));
        if (res[0])
            res[0][i] = vmap_interp2(map + BIRTHSIM_VMAP_S, nS, mS, PI, nPI, mPI, map + BIRTHSIM_VMAP_INV,
                                     BIRTHSIM_VMAP_S_MAX, sigma, p);
        if (res[1]) res[1][i] = (pos ? s * qmax : 0) + (!pos ? -(s * qmin) : 0);
    }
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
