/*
 * birthsim batch of runs in lanes (hand-written; copied into generated/ by codegen).
 *
 * birthsim_simulate_lanes runs up to BIRTHSIM_LANES_N closed-loop runs at once: every
 * quantity of the plant step and of the controller law is a vector of BIRTHSIM_LANES_N
 * doubles, one lane per run, laid out structure-of-arrays (element i of lane l at
 * [i][l]).  The kernels are generated from the same SX functions as the scalar code
 * (codegen/lanes.py, birthsim_lanes_kern.h) and compiled here three times, for the x86-64
 * baseline (SSE2), AVX2 and AVX-512F (#pragma GCC target); birthsim_lanes_isa picks the
 * widest the CPU runs (cpuid).  The valve-map lookups (a data-dependent gather) run per
 * lane through the scalar kernels of birthsim_vmap.c.
 *
 * Per period, what birthsim_simulate does, lane by lane, in the same order with the same
 * operations; the library is compiled -std=c99 (no floating-point contraction), so with
 * exact = 1 every lane is bit for bit the scalar run.  With exact = 0 the transcendental
 * functions are glibc's vector versions (libmvec, within 4 ulp per call).
 *
 * A lane whose run stops (BIRTHSIM_DIVERGED, BIRTHSIM_OUT_OF_MODEL: the tests of
 * birthsim_sim.c) gets its status, its periods logged and its final state, as
 * birthsim_simulate would return them; its slot is then masked: refilled with a running
 * lane's state and inputs (so that it computes finite numbers at the same cost) and never
 * written out again.  The call returns when every lane has stopped or finished.
 */
#include <math.h>
#include <string.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_controllers.h"
#include "birthsim_sim.h"
#include "birthsim_vmap.h"
#include "birthsim_lanes_n.h"
#include "birthsim_lanes.h"

/* GCC on x86-64 (vector extensions, #pragma GCC target, libmvec's x86-64 vector ABI); elsewhere the
 * lane driver is a stub: birthsim_lanes_n() is 0 and the runtime runs one by one */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define BL_HAVE_LANES 1
#include <immintrin.h>
#endif

#ifdef BL_HAVE_LANES

#pragma GCC diagnostic ignored "-Wpsabi"

typedef double bl_v __attribute__((vector_size(BIRTHSIM_LANES_N * sizeof(double))));
typedef long long bl_m __attribute__((vector_size(BIRTHSIM_LANES_N * sizeof(double))));
#define BL_CAT_(a, b) a##b
#define BL_CAT(a, b) BL_CAT_(a, b)
#define BL_SPLAT(c) ((bl_v)BIRTHSIM_LANES_SPLAT(c))   /* every lane c (also -0.0) */
/* a mask (all ones / all zeros per lane) as CasADi's 1.0 / 0.0 */
#define BL_TRUTH(m) ((bl_v)((bl_m)(m) & (bl_m)BL_SPLAT(1.)))
#define BL_SEL(m, a, b) ((bl_v)(((bl_m)(a) & (m)) | ((bl_m)(b) & ~(m))))

static inline bl_v BL_LOAD(const double *p) { bl_v v; memcpy(&v, p, sizeof v); return v; }
static inline void BL_STORE(double *p, bl_v v) { memcpy(p, &v, sizeof v); }

static const int MEAS_FROM_STATE[BIRTHSIM_MEAS_N] = BIRTHSIM_MEAS_FROM_STATE;

/* every lane's vectors, structure-of-arrays */
typedef struct {
    double x[BIRTHSIM_STATE_N][BIRTHSIM_LANES_N], x_next[BIRTHSIM_STATE_N][BIRTHSIM_LANES_N];
    double xi[BIRTHSIM_XI_N][BIRTHSIM_LANES_N], xi_next[BIRTHSIM_XI_N][BIRTHSIM_LANES_N];
    double xi_dot[BIRTHSIM_XI_N][BIRTHSIM_LANES_N];
    double meas[BIRTHSIM_MEAS_N][BIRTHSIM_LANES_N], ref[BIRTHSIM_REF_N][BIRTHSIM_LANES_N];
    double sched[BIRTHSIM_SCHED_N][BIRTHSIM_LANES_N], fext[BIRTHSIM_FORCE_N][BIRTHSIM_LANES_N];
    double pp[BIRTHSIM_P_N][BIRTHSIM_LANES_N], pc[BIRTHSIM_P_N][BIRTHSIM_LANES_N], h[BIRTHSIM_LANES_N];
    double U[BIRTHSIM_VOLTAGES_N][BIRTHSIM_LANES_N], q[BIRTHSIM_FLOWS_N][BIRTHSIM_LANES_N];
    double z[BIRTHSIM_LOG_G_Z_N][BIRTHSIM_LANES_N], u_at[BIRTHSIM_LOG_G_U_AT_N][BIRTHSIM_LANES_N];
    double q_req[BIRTHSIM_LOG_G_Q_REQ_N][BIRTHSIM_LANES_N], q_sat[BIRTHSIM_LOG_G_Q_SAT_N][BIRTHSIM_LANES_N];
    double gains[BIRTHSIM_LOG_G_GAINS_N][BIRTHSIM_LANES_N], f_hat[BIRTHSIM_LOG_G_F_HAT_N][BIRTHSIM_LANES_N];
    /* the law's rates before the anti-windup stage, its flows' sensitivity to xi1, xi2 (4 x 2, by column),
     * the stage's flags */
    double xi_rate[BIRTHSIM_XI_N][BIRTHSIM_LANES_N], dq_dxi[2 * BIRTHSIM_Q_REQ_N][BIRTHSIM_LANES_N];
    double aw[BIRTHSIM_LOG_G_AW_N][BIRTHSIM_LANES_N];
    const double *map_plant[BIRTHSIM_LANES_N], *map_ctl[BIRTHSIM_LANES_N];
    /* the plant maps' forward grids per lane, for the vector lookup (fw_uniform: every lane's
     * map has uniform U and P grids, birthsim_vmap.c's "exact" index) */
    int fw_uniform;
    double fw_lo[2][BIRTHSIM_LANES_N], fw_hi[2][BIRTHSIM_LANES_N];        /* U_LO, U_HI; P_LO, P_HI */
    double fw_g0[2][BIRTHSIM_LANES_N], fw_dg[2][BIRTHSIM_LANES_N];        /* grid[0], grid[n-1] - grid[0] */
    double fw_n1[2][BIRTHSIM_LANES_N];                                   /* n - 1 */
    long long fw_n2[2][BIRTHSIM_LANES_N];                                /* n - 2: the last cell */
} bl_ctx;

/* the three instruction sets; the SSE2 one is the x86-64 baseline */
#define BL_SFX sse2
#define BL_W 2
#define BL_MV b
typedef double bl_nat2 __attribute__((vector_size(2 * sizeof(double))));
#define bl_nat bl_nat2
#define BL_SQRT_NAT(a) ((bl_nat2)_mm_sqrt_pd((__m128d)(a)))
#include "birthsim_lanes_isa.h"
#undef BL_SFX
#undef BL_W
#undef BL_MV
#undef bl_nat
#undef BL_SQRT_NAT

#pragma GCC push_options
#pragma GCC target("avx2")
#define BL_SFX avx2
#define BL_W 4
#define BL_MV d
typedef double bl_nat4 __attribute__((vector_size(4 * sizeof(double))));
#define bl_nat bl_nat4
#define BL_SQRT_NAT(a) ((bl_nat4)_mm256_sqrt_pd((__m256d)(a)))
#include "birthsim_lanes_isa.h"
#undef BL_SFX
#undef BL_W
#undef BL_MV
#undef bl_nat
#undef BL_SQRT_NAT
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f")
#define BL_SFX avx512
#define BL_W 8
#define BL_MV e
typedef double bl_nat8 __attribute__((vector_size(8 * sizeof(double))));
#define bl_nat bl_nat8
#define BL_SQRT_NAT(a) ((bl_nat8)_mm512_sqrt_pd((__m512d)(a)))
#include "birthsim_lanes_isa.h"
#undef BL_SFX
#undef BL_W
#undef BL_MV
#undef bl_nat
#undef BL_SQRT_NAT
#pragma GCC pop_options

typedef void (*bl_period_fn)(bl_ctx *, int, long, double, int, int);
static const bl_period_fn PERIOD[3] = {bl_period_sse2, bl_period_avx2, bl_period_avx512};

int birthsim_lanes_n(void) { return BIRTHSIM_LANES_N; }

int birthsim_lanes_isa(void) {
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return BIRTHSIM_LANES_ISA_AVX512;
    if (__builtin_cpu_supports("avx2")) return BIRTHSIM_LANES_ISA_AVX2;
    return BIRTHSIM_LANES_ISA_SSE2;
}

/* the tests of birthsim_sim.c (plant_ok, model_ok) on lane l */
static int lane_status(const bl_ctx *c, int l) {
    const double *map = c->map_plant[l];
    const double P_lo = map[BIRTHSIM_VMAP_H_P_LO] * (1.0 - BIRTHSIM_MODEL_P_TOL);
    const double P_hi = map[BIRTHSIM_VMAP_H_P_HI] * (1.0 + BIRTHSIM_MODEL_P_TOL);
    int i;
    for (i = 0; i < BIRTHSIM_STATE_N; ++i)
        if (!isfinite(c->x[i][l])) return BIRTHSIM_DIVERGED;
    for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i)
        if (c->x[BIRTHSIM_STATE_G_P + i][l] <= 0.0) return BIRTHSIM_DIVERGED;
    for (i = 0; i < BIRTHSIM_STATE_G_T_N; ++i)
        if (c->x[BIRTHSIM_STATE_G_T + i][l] <= 0.0) return BIRTHSIM_DIVERGED;
    if (fabs(c->x[BIRTHSIM_STATE_Y1][l]) > BIRTHSIM_STROKE_FACTOR * c->pp[BIRTHSIM_P_L1][l]) return BIRTHSIM_DIVERGED;
    if (fabs(c->x[BIRTHSIM_STATE_Y2][l]) > BIRTHSIM_STROKE_FACTOR * c->pp[BIRTHSIM_P_L2][l]) return BIRTHSIM_DIVERGED;
    for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i) {
        const double P = c->x[BIRTHSIM_STATE_G_P + i][l];
        if (P < P_lo || P > P_hi) return BIRTHSIM_OUT_OF_MODEL;
    }
    for (i = 0; i < BIRTHSIM_STATE_G_T_N; ++i) {
        const double T = c->x[BIRTHSIM_STATE_G_T + i][l];
        if (T < BIRTHSIM_MODEL_T_MIN || T > BIRTHSIM_MODEL_T_MAX) return BIRTHSIM_OUT_OF_MODEL;
    }
    for (i = 0; i < BIRTHSIM_STATE_G_QDOT_N; ++i)
        if (fabs(c->x[BIRTHSIM_STATE_G_QDOT + i][l]) > BIRTHSIM_MODEL_V_MAX) return BIRTHSIM_OUT_OF_MODEL;
    return BIRTHSIM_OK;
}

/* the forward grids of lane l's plant map into the vector lookup's tables */
static void lane_grids(bl_ctx *c, int l) {
    const double *m = c->map_plant[l];
    const long long n[2] = {(long long)m[BIRTHSIM_VMAP_H_N_U], (long long)m[BIRTHSIM_VMAP_H_N_P]};
    const double *g[2] = {m + BIRTHSIM_VMAP_U, m + BIRTHSIM_VMAP_P};
    int d;
    c->fw_lo[0][l] = m[BIRTHSIM_VMAP_H_U_LO]; c->fw_hi[0][l] = m[BIRTHSIM_VMAP_H_U_HI];
    c->fw_lo[1][l] = m[BIRTHSIM_VMAP_H_P_LO]; c->fw_hi[1][l] = m[BIRTHSIM_VMAP_H_P_HI];
    for (d = 0; d < 2; ++d) {
        c->fw_g0[d][l] = g[d][0];
        c->fw_dg[d][l] = g[d][n[d] - 1] - g[d][0];
        c->fw_n1[d][l] = (double)(n[d] - 1);
        c->fw_n2[d][l] = n[d] - 2;
    }
}

/* slot l computes with lane src's state, parameters and maps from now on */
static void lane_copy(bl_ctx *c, int l, int src) {
    int i;
    for (i = 0; i < BIRTHSIM_STATE_N; ++i) c->x[i][l] = c->x[i][src];
    for (i = 0; i < BIRTHSIM_XI_N; ++i) c->xi[i][l] = c->xi[i][src];
    for (i = 0; i < BIRTHSIM_P_N; ++i) { c->pp[i][l] = c->pp[i][src]; c->pc[i][l] = c->pc[i][src]; }
    c->map_plant[l] = c->map_plant[src];
    c->map_ctl[l] = c->map_ctl[src];
    lane_grids(c, l);
}

/* the lane's column j of a structure-of-arrays block into a row */
#define BL_ROW(dst, block, n, l) do { int j_; for (j_ = 0; j_ < (n); ++j_) (dst)[j_] = (block)[j_][l]; } while (0)

int birthsim_simulate_lanes(int controller, int n_lanes, long n_periods, long n_sub, double h,
                            const double *const *p_plant, const double *const *p_ctl,
                            const double *const *map_plant, const double *const *map_ctl,
                            double *const *x, double *const *xi,
                            const double *const *ref, const double *const *sched, const double *const *fext,
                            double *const *log, long *n_done, int *status, int isa, int exact)
{
    static bl_ctx ctx_zero;
    bl_ctx c = ctx_zero;
    int src[BIRTHSIM_LANES_N];      /* whose inputs slot l reads: itself while it runs, a running lane after */
    int running[BIRTHSIM_LANES_N];
    int l, i, n_running, lugre;
    long k;
    bl_period_fn period;

    if (n_lanes < 1 || n_lanes > BIRTHSIM_LANES_N || n_periods < 0 || n_sub < 1 || !(h > 0.0)) return BIRTHSIM_BAD_ARGS;
    if (controller < 0 || controller >= BIRTHSIM_N_CONTROLLERS) return BIRTHSIM_BAD_ARGS;
    if (isa == BIRTHSIM_LANES_ISA_BEST) isa = birthsim_lanes_isa();
    if (isa < BIRTHSIM_LANES_ISA_SSE2 || isa > birthsim_lanes_isa()) return BIRTHSIM_BAD_ARGS;
    for (l = 0; l < n_lanes; ++l) {
        if (!p_plant[l] || !p_ctl[l] || !x[l] || !xi[l] || !ref[l] || !sched[l] || !fext[l] || !log[l])
            return BIRTHSIM_BAD_ARGS;
        if (birthsim_vmap_check(map_plant[l]) || birthsim_vmap_check(map_ctl[l])) return BIRTHSIM_BAD_ARGS;
    }
    /* one friction law per call (the plant step of birthsim_plant_step_fn, in lanes) */
    lugre = p_plant[0][BIRTHSIM_P_FRICTION_LUGRE] > 0.5;
    for (l = 1; l < n_lanes; ++l)
        if ((p_plant[l][BIRTHSIM_P_FRICTION_LUGRE] > 0.5) != lugre) return BIRTHSIM_BAD_ARGS;
    period = PERIOD[isa];
    for (l = 0; l < BIRTHSIM_LANES_N; ++l) {
        const int s = l < n_lanes ? l : 0;     /* slots beyond n_lanes: masked from the start */
        src[l] = s;
        running[l] = l < n_lanes;
        for (i = 0; i < BIRTHSIM_STATE_N; ++i) c.x[i][l] = x[s][i];
        for (i = 0; i < BIRTHSIM_XI_N; ++i) c.xi[i][l] = xi[s][i];
        for (i = 0; i < BIRTHSIM_P_N; ++i) { c.pp[i][l] = p_plant[s][i]; c.pc[i][l] = p_ctl[s][i]; }
        c.map_plant[l] = map_plant[s];
        c.map_ctl[l] = map_ctl[s];
        c.h[l] = h;
        lane_grids(&c, l);
    }
    c.fw_uniform = 1;
    for (l = 0; l < n_lanes; ++l)
        if (map_plant[l][BIRTHSIM_VMAP_H_MODE_U] != BIRTHSIM_VMAP_LOOKUP_UNIFORM
            || map_plant[l][BIRTHSIM_VMAP_H_MODE_P] != BIRTHSIM_VMAP_LOOKUP_UNIFORM) c.fw_uniform = 0;
    for (l = 0; l < n_lanes; ++l) { n_done[l] = 0; status[l] = BIRTHSIM_OK; }
    n_running = n_lanes;
    for (k = 0; k < n_periods && n_running > 0; ++k) {
        for (l = 0; l < BIRTHSIM_LANES_N; ++l) {
            const double *r = ref[src[l]] + k * BIRTHSIM_REF_N, *s = sched[src[l]] + k * BIRTHSIM_SCHED_N;
            const double *f = fext[src[l]] + k * BIRTHSIM_FORCE_N;
            for (i = 0; i < BIRTHSIM_REF_N; ++i) c.ref[i][l] = r[i];
            for (i = 0; i < BIRTHSIM_SCHED_N; ++i) c.sched[i][l] = s[i];
            for (i = 0; i < BIRTHSIM_FORCE_N; ++i) c.fext[i][l] = f[i];
        }
        /* the state at the period's start and the integrators the controller uses, for the log */
        for (l = 0; l < n_lanes; ++l) {
            double *row = log[l] + k * BIRTHSIM_LOG_N;
            if (!running[l]) continue;
            BL_ROW(row + BIRTHSIM_LOG_G_X, c.x, BIRTHSIM_STATE_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_XI, c.xi, BIRTHSIM_XI_N, l);
        }
        period(&c, controller, n_sub, h, exact, lugre);
        memcpy(c.xi, c.xi_next, sizeof c.xi);
        for (l = 0; l < n_lanes; ++l) {
            double *row = log[l] + k * BIRTHSIM_LOG_N;
            int st;
            if (!running[l]) continue;
            BL_ROW(row + BIRTHSIM_LOG_G_U, c.U, BIRTHSIM_LOG_G_U_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_Z, c.z, BIRTHSIM_LOG_G_Z_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_U_AT, c.u_at, BIRTHSIM_LOG_G_U_AT_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_Q_REQ, c.q_req, BIRTHSIM_LOG_G_Q_REQ_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_Q_SAT, c.q_sat, BIRTHSIM_LOG_G_Q_SAT_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_GAINS, c.gains, BIRTHSIM_LOG_G_GAINS_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_F_HAT, c.f_hat, BIRTHSIM_LOG_G_F_HAT_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_AW, c.aw, BIRTHSIM_LOG_G_AW_N, l);
            BL_ROW(row + BIRTHSIM_LOG_G_MEAS, c.meas, BIRTHSIM_MEAS_N, l);
            n_done[l] = k + 1;
            st = lane_status(&c, l);
            if (st != BIRTHSIM_OK) {
                status[l] = st;
                running[l] = 0;
                --n_running;
            }
        }
        /* masked slots (stopped runs, padding) follow a running lane */
        for (l = 0; l < BIRTHSIM_LANES_N; ++l) {
            int d;
            const int follows = src[l] >= 0 && src[l] != l && src[l] < n_lanes && running[src[l]];
            if ((l < n_lanes && running[l]) || follows) continue;
            if (l < n_lanes && src[l] == l) {   /* just stopped: its final state out, as birthsim_simulate leaves it */
                BL_ROW(x[l], c.x, BIRTHSIM_STATE_N, l);
                BL_ROW(xi[l], c.xi, BIRTHSIM_XI_N, l);
                src[l] = -1;
            }
            if (n_running == 0) continue;
            for (d = 0; d < n_lanes && !running[d]; ++d) {}
            src[l] = d;
            lane_copy(&c, l, d);
        }
    }
    for (l = 0; l < n_lanes; ++l) {
        if (!running[l]) continue;
        BL_ROW(x[l], c.x, BIRTHSIM_STATE_N, l);
        BL_ROW(xi[l], c.xi, BIRTHSIM_XI_N, l);
    }
    return BIRTHSIM_OK;
}

#else   /* no lanes on this compiler/architecture */

int birthsim_lanes_n(void) { return 0; }
int birthsim_lanes_isa(void) { return BIRTHSIM_LANES_ISA_BEST; }
int birthsim_simulate_lanes(int controller, int n_lanes, long n_periods, long n_sub, double h,
                            const double *const *p_plant, const double *const *p_ctl,
                            const double *const *map_plant, const double *const *map_ctl,
                            double *const *x, double *const *xi,
                            const double *const *ref, const double *const *sched, const double *const *fext,
                            double *const *log, long *n_done, int *status, int isa, int exact)
{
    return BIRTHSIM_BAD_ARGS;
}

#endif
