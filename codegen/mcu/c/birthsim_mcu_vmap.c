/*
 * birthsim valve-map lookup on a microcontroller: see birthsim_mcu_vmap.h.  No state, no
 * allocation.  The same arithmetic as birthsim_vmap.c (casadi_interpn's linear mode), in
 * casadi_real, reading a compiled-in table of bsm_map_t.
 */
#include <math.h>

#include "birthsim_vmap_layout.h"
#include "birthsim_mcu_vmap.h"

typedef casadi_real real;

#if defined(BIRTHSIM_MCU_FLOAT32) && BIRTHSIM_MCU_FLOAT32
#define R_FMIN fminf
#define R_FMAX fmaxf
#define R_SQRT sqrtf
#define R_FABS fabsf
#else
#define R_FMIN fmin
#define R_FMAX fmax
#define R_SQRT sqrt
#define R_FABS fabs
#endif

/* casadi_low of modes 1 (exact: uniform grid) and 2 (binary search): the cell of x */
static int vmap_low(real x, const bsm_map_t *grid, int ng, int mode) {
    if (mode == BIRTHSIM_VMAP_LOOKUP_UNIFORM) {
        real g0 = (real)grid[0], dg = (real)grid[ng - 1] - g0;
        int ret = (int)((x - g0) * (real)(ng - 1) / dg);
        if (ret < 0) ret = 0;
        if (ret > ng - 2) ret = ng - 2;
        return ret;
    } else {
        int start, stop, pivot;
        if (ng < 2 || x < (real)grid[1]) return 0;
        if (x > (real)grid[ng - 1]) return ng - 2;
        start = 0;
        stop = ng - 1;
        while (1) {
            pivot = (stop + start) / 2;
            if (x < (real)grid[pivot]) {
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
static real vmap_interp1(const bsm_map_t *g, int n, int mode, const bsm_map_t *v, real x) {
    int j = vmap_low(x, g, n, mode);
    real a = (x - (real)g[j]) / ((real)g[j + 1] - (real)g[j]), r = 0;
    r += (1 - a) * (real)v[j];
    r += a * (real)v[j + 1];
    return r;
}

/* bilinear interpolation of v[i1 * ld + i0] on grids g0 (n0, fastest) x g1 (n1) at (x0, x1):
 * casadi_interpn with ndim 2, corners (0,0), (1,0), (0,1), (1,1) in that order */
static real vmap_interp2(const bsm_map_t *g0, int n0, int mode0, const bsm_map_t *g1, int n1, int mode1,
                         const bsm_map_t *v, int ld, real x0, real x1) {
    int j0 = vmap_low(x0, g0, n0, mode0), j1 = vmap_low(x1, g1, n1, mode1);
    real a0 = (x0 - (real)g0[j0]) / ((real)g0[j0 + 1] - (real)g0[j0]);
    real a1 = (x1 - (real)g1[j1]) / ((real)g1[j1 + 1] - (real)g1[j1]), r = 0;
    const bsm_map_t *c = v + j0 + j1 * ld;
    r += ((1 - a0) * (1 - a1)) * (real)c[0];
    r += (a0 * (1 - a1)) * (real)c[1];
    r += ((1 - a0) * a1) * (real)c[ld];
    r += (a0 * a1) * (real)c[ld + 1];
    return r;
}

static real vmap_sign(real x) { return x < 0 ? -1 : x > 0 ? 1 : x; }

int birthsim_vmap_inverse(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem) {
    const birthsim_mcu_map *m = &birthsim_mcu_inverse_map;
    int i;
    (void)iw; (void)w; (void)mem;
    if (!arg[0] || !arg[1]) return 1;
    for (i = 0; i < 4; ++i) {
        const real q = arg[0][i], p = R_FMIN(R_FMAX(arg[1][i], (real)m->pi_lo), (real)m->pi_hi);
        const real qmax = vmap_interp1(m->pi, m->n_pi, m->mode_pi, m->qmax, p);
        const real qmin = vmap_interp1(m->pi, m->n_pi, m->mode_pi, m->qmin, p);
        /* the request as a fraction of what the valve delivers that way, saturated to [-1, 1];
         * both branches evaluated and summed as CasADi's if_else does */
        const int fill = 0 <= q;
        real s = (fill ? q / qmax : 0) + (!fill ? -(q / qmin) : 0), sigma;
        int pos;
        s = R_FMIN(R_FMAX(s, -1), 1);
        pos = 0 <= s;
        sigma = vmap_sign(s) * R_SQRT(R_FABS(s));
        if (res[0]) res[0][i] = vmap_interp2(m->s, m->n_s, m->mode_s, m->pi, m->n_pi, m->mode_pi, m->inv, m->n_s,
                                             sigma, p);
        if (res[1]) res[1][i] = (pos ? s * qmax : 0) + (!pos ? -(s * qmin) : 0);
    }
    return 0;
}

int birthsim_vmap_forward(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem) {
    (void)arg; (void)res; (void)iw; (void)w; (void)mem;
    return 1;
}
