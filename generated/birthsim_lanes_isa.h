/*
 * birthsim lane kernels for one instruction set (hand-written; copied into generated/ by codegen).
 *
 * Included by birthsim_lanes.c once per instruction set, inside its #pragma GCC target, with
 *   BL_SFX      the name suffix of this set (sse2, avx2, avx512),
 *   BL_W        the doubles of one native vector (2, 4, 8),
 *   BL_MV       the vector-ABI letter of glibc's libmvec for it (b, d, e),
 *   bl_nat      a vector of BL_W doubles, BL_SQRT_NAT(a) its correctly rounded square root.
 * It defines the helpers BL_F(name) the generated kernels (birthsim_lanes_kern.h, included
 * here) call, and BL_K(period): one control period of all lanes.
 *
 * Every helper gives, lane by lane, what CasADi's scalar C gives: comparisons and logic 1.0
 * or 0.0, if_else_zero (c ? x : 0), casadi_sign, fmin/fmax as glibc's x86-64 ones (the first
 * argument when the second is NaN, else x < y ? x : y / x > y ? x : y), fabs by the sign bit,
 * sqrt the correctly rounded instruction.  The math functions take the flag ex: 1 the scalar
 * libm per lane (bit for bit), 0 libmvec where glibc has the function (else libm per lane).
 */
#define BL_K(name) BL_CAT(bl_##name##_, BL_SFX)
#define BL_F(name) BL_CAT(blf_##name##_, BL_SFX)
#define BL_MVEC(name) BL_CAT(BL_CAT(BL_CAT(BL_CAT(_ZGV, BL_MV), N), BL_CAT(BL_W, v_)), name)
#define BL_MVEC2(name) BL_CAT(BL_CAT(BL_CAT(BL_CAT(_ZGV, BL_MV), N), BL_CAT(BL_W, vv_)), name)

/* libmvec's entry points of this set (glibc >= 2.35 for tanh, asin, expm1, atan) */
bl_nat BL_MVEC(exp)(bl_nat);
bl_nat BL_MVEC(log)(bl_nat);
bl_nat BL_MVEC(sin)(bl_nat);
bl_nat BL_MVEC(cos)(bl_nat);
bl_nat BL_MVEC(tanh)(bl_nat);
bl_nat BL_MVEC(asin)(bl_nat);
bl_nat BL_MVEC(atan)(bl_nat);
bl_nat BL_MVEC(expm1)(bl_nat);
bl_nat BL_MVEC2(pow)(bl_nat, bl_nat);

/* one libm call per lane */
#define BL_EACH1(x, fn) do { double t_[BIRTHSIM_LANES_N]; int l_; memcpy(t_, &x, sizeof t_); \
        for (l_ = 0; l_ < BIRTHSIM_LANES_N; ++l_) { t_[l_] = fn(t_[l_]); } memcpy(&x, t_, sizeof t_); } while (0)
#define BL_EACH2(x, y, fn) do { double t_[BIRTHSIM_LANES_N], u_[BIRTHSIM_LANES_N]; int l_; memcpy(t_, &x, sizeof t_); \
        memcpy(u_, &y, sizeof u_); for (l_ = 0; l_ < BIRTHSIM_LANES_N; ++l_) { t_[l_] = fn(t_[l_], u_[l_]); } \
        memcpy(&x, t_, sizeof t_); } while (0)
/* one libmvec call per native vector */
#define BL_VEC1(x, fn) do { bl_nat a_[BIRTHSIM_LANES_N / BL_W]; int j_; memcpy(a_, &x, sizeof a_); \
        for (j_ = 0; j_ < BIRTHSIM_LANES_N / BL_W; ++j_) { a_[j_] = BL_MVEC(fn)(a_[j_]); } memcpy(&x, a_, sizeof a_); } while (0)
#define BL_VEC2(x, y, fn) do { bl_nat a_[BIRTHSIM_LANES_N / BL_W], b_[BIRTHSIM_LANES_N / BL_W]; int j_; \
        memcpy(a_, &x, sizeof a_); memcpy(b_, &y, sizeof b_); \
        for (j_ = 0; j_ < BIRTHSIM_LANES_N / BL_W; ++j_) { a_[j_] = BL_MVEC2(fn)(a_[j_], b_[j_]); } \
        memcpy(&x, a_, sizeof a_); } while (0)

#define BL_DEF_MVEC1(fn) static inline bl_v BL_F(fn)(bl_v x, int ex) \
    { if (ex) BL_EACH1(x, fn); else BL_VEC1(x, fn); return x; }
#define BL_DEF_LIBM1(fn) static inline bl_v BL_F(fn)(bl_v x, int ex) { (void)ex; BL_EACH1(x, fn); return x; }
#define BL_DEF_LIBM2(fn) static inline bl_v BL_F(fn)(bl_v x, bl_v y, int ex) \
    { (void)ex; BL_EACH2(x, y, fn); return x; }

BL_DEF_MVEC1(exp) BL_DEF_MVEC1(log) BL_DEF_MVEC1(sin) BL_DEF_MVEC1(cos) BL_DEF_MVEC1(tanh)
BL_DEF_MVEC1(asin) BL_DEF_MVEC1(atan) BL_DEF_MVEC1(expm1)
BL_DEF_LIBM1(tan) BL_DEF_LIBM1(acos) BL_DEF_LIBM1(sinh) BL_DEF_LIBM1(cosh) BL_DEF_LIBM1(asinh)
BL_DEF_LIBM1(acosh) BL_DEF_LIBM1(atanh) BL_DEF_LIBM1(log1p) BL_DEF_LIBM1(erf) BL_DEF_LIBM1(floor)
BL_DEF_LIBM1(ceil)
BL_DEF_LIBM2(atan2) BL_DEF_LIBM2(fmod) BL_DEF_LIBM2(hypot) BL_DEF_LIBM2(copysign)
static inline bl_v BL_F(pow)(bl_v x, bl_v y, int ex) { if (ex) BL_EACH2(x, y, pow); else BL_VEC2(x, y, pow); return x; }

static inline bl_v BL_F(sqrt)(bl_v x) {
    bl_nat a[BIRTHSIM_LANES_N / BL_W];
    int j;
    memcpy(a, &x, sizeof a);
    for (j = 0; j < BIRTHSIM_LANES_N / BL_W; ++j) a[j] = BL_SQRT_NAT(a[j]);
    memcpy(&x, a, sizeof a);
    return x;
}
static inline bl_v BL_F(fabs)(bl_v x) { return (bl_v)((bl_m)x & ~(bl_m)BL_SPLAT(-0.0)); }
static inline bl_v BL_F(not)(bl_v x) { return BL_TRUTH(x == BL_SPLAT(0.)); }
static inline bl_v BL_F(lt)(bl_v x, bl_v y) { return BL_TRUTH(x < y); }
static inline bl_v BL_F(le)(bl_v x, bl_v y) { return BL_TRUTH(x <= y); }
static inline bl_v BL_F(eq)(bl_v x, bl_v y) { return BL_TRUTH(x == y); }
static inline bl_v BL_F(ne)(bl_v x, bl_v y) { return BL_TRUTH(x != y); }
static inline bl_v BL_F(and)(bl_v x, bl_v y) { return BL_TRUTH((bl_m)(x != BL_SPLAT(0.)) & (bl_m)(y != BL_SPLAT(0.))); }
static inline bl_v BL_F(or)(bl_v x, bl_v y) { return BL_TRUTH((bl_m)(x != BL_SPLAT(0.)) | (bl_m)(y != BL_SPLAT(0.))); }
static inline bl_v BL_F(if_else_zero)(bl_v c, bl_v x) { return (bl_v)((bl_m)x & (bl_m)(c != BL_SPLAT(0.))); }
static inline bl_v BL_F(fmin)(bl_v x, bl_v y) { return BL_SEL((bl_m)(y != y) | (bl_m)(x < y), x, y); }
static inline bl_v BL_F(fmax)(bl_v x, bl_v y) { return BL_SEL((bl_m)(y != y) | (bl_m)(x > y), x, y); }
static inline bl_v BL_F(sign)(bl_v x) {
    return BL_SEL((bl_m)(x < BL_SPLAT(0.)), BL_SPLAT(-1.), BL_SEL((bl_m)(x > BL_SPLAT(0.)), BL_SPLAT(1.), x));
}

#include "birthsim_lanes_kern.h"

/*
 * The plant's forward valve map of every lane at once, for maps with uniform grids: what
 * birthsim_vmap_forward computes (clamp, casadi_low's "exact" index, bilinear weights and
 * corners in its order), the index and weights as vectors, the grid points and table
 * corners gathered lane by lane.
 */
static void BL_K(forward)(bl_ctx *c) {
    double g_lo[2][BIRTHSIM_LANES_N], g_hi[2][BIRTHSIM_LANES_N], cn[4][BIRTHSIM_LANES_N];
    long long j[2][BIRTHSIM_LANES_N];
    bl_v v[2];
    int i, d, l;
    for (i = 0; i < BIRTHSIM_FLOWS_N; ++i) {
        bl_v a[2], r;
        v[0] = BL_LOAD(c->U[i]);
        v[1] = BL_LOAD(c->x[BIRTHSIM_STATE_G_P + i]);
        for (d = 0; d < 2; ++d) {
            bl_m k, n2;
            v[d] = BL_F(fmin)(BL_F(fmax)(v[d], BL_LOAD(c->fw_lo[d])), BL_LOAD(c->fw_hi[d]));
            k = __builtin_convertvector((v[d] - BL_LOAD(c->fw_g0[d])) * BL_LOAD(c->fw_n1[d]) / BL_LOAD(c->fw_dg[d]),
                                        bl_m);
            memcpy(&n2, c->fw_n2[d], sizeof n2);
            k = (bl_m)BL_SEL((bl_m)(k < (bl_m){0}), (bl_v)(bl_m){0}, (bl_v)k);
            k = (bl_m)BL_SEL((bl_m)(k > n2), (bl_v)n2, (bl_v)k);
            memcpy(j[d], &k, sizeof k);
        }
        for (l = 0; l < BIRTHSIM_LANES_N; ++l) {
            const double *m = c->map_plant[l];
            const double *gu = m + BIRTHSIM_VMAP_U + j[0][l], *gp = m + BIRTHSIM_VMAP_P + j[1][l];
            const double *q = m + BIRTHSIM_VMAP_Q + j[0][l] + j[1][l] * BIRTHSIM_VMAP_U_MAX;
            g_lo[0][l] = gu[0]; g_hi[0][l] = gu[1];
            g_lo[1][l] = gp[0]; g_hi[1][l] = gp[1];
            cn[0][l] = q[0]; cn[1][l] = q[1]; cn[2][l] = q[BIRTHSIM_VMAP_U_MAX]; cn[3][l] = q[BIRTHSIM_VMAP_U_MAX + 1];
        }
        for (d = 0; d < 2; ++d)
            a[d] = (v[d] - BL_LOAD(g_lo[d])) / (BL_LOAD(g_hi[d]) - BL_LOAD(g_lo[d]));
        r = BL_SPLAT(0.);
        r += ((BL_SPLAT(1.) - a[0]) * (BL_SPLAT(1.) - a[1])) * BL_LOAD(cn[0]);
        r += (a[0] * (BL_SPLAT(1.) - a[1])) * BL_LOAD(cn[1]);
        r += ((BL_SPLAT(1.) - a[0]) * a[1]) * BL_LOAD(cn[2]);
        r += (a[0] * a[1]) * BL_LOAD(cn[3]);
        BL_STORE(c->q[i], r);
    }
}

/*
 * One control period of every lane, as birthsim_simulate does it for one run: meas from the
 * state, the controller's law (lanes) and its inverse map (per lane, the scalar kernel), the
 * anti-windup stage (lanes), the integrators advanced by forward Euler, n_sub plant steps: the forward map (per lane) then
 * the step's flow part (lanes) of the call's friction law (lugre: friction_lugre = 1 in every
 * lane's parameters, 0: eq. (9) in every lane's; birthsim_simulate_lanes checks they agree).
 * ex = 1 (exact) runs the kernels that divide as CasADi's C does, ex = 0 (fast) those that
 * invert each shared denominator once (codegen/lanes.py kernel).
 */
static void BL_K(period)(bl_ctx *c, int controller, long n_sub, double h, int ex, int lugre) {
    void (*const step)(const double *const *, double *const *, int) = ex
        ? (lugre ? BL_K(plant_step_flows_lugre) : BL_K(plant_step_flows_eq9))
        : (lugre ? BL_K(plant_step_flows_lugre_fast) : BL_K(plant_step_flows_eq9_fast));
    const double tc = h * (double)n_sub;
    int i, l;
    long s;
    for (i = 0; i < BIRTHSIM_MEAS_N; ++i)
        for (l = 0; l < BIRTHSIM_LANES_N; ++l) c->meas[i][l] = c->x[MEAS_FROM_STATE[i]][l];
    {
        const double *arg[5];
        double *res[7];
        arg[0] = c->meas[0]; arg[1] = c->ref[0]; arg[2] = c->sched[0]; arg[3] = c->xi[0]; arg[4] = c->pc[0];
        res[0] = c->xi_rate[0]; res[1] = c->z[0]; res[2] = c->u_at[0]; res[3] = c->q_req[0]; res[4] = c->gains[0];
        res[5] = c->f_hat[0]; res[6] = c->dq_dxi[0];
        (ex ? BL_K(laws) : BL_K(laws_fast))[controller](arg, res, ex);
    }
    for (l = 0; l < BIRTHSIM_LANES_N; ++l) {
        double q[BIRTHSIM_FLOWS_N], P[BIRTHSIM_MEAS_G_P_N], U[BIRTHSIM_VOLTAGES_N], q_sat[BIRTHSIM_FLOWS_N];
        const double *arg[3];
        double *res[2];
        for (i = 0; i < BIRTHSIM_FLOWS_N; ++i) q[i] = c->q_req[i][l];
        for (i = 0; i < BIRTHSIM_MEAS_G_P_N; ++i) P[i] = c->meas[BIRTHSIM_MEAS_G_P + i][l];
        arg[0] = q; arg[1] = P; arg[2] = c->map_ctl[l];
        res[0] = U; res[1] = q_sat;
        birthsim_vmap_inverse(arg, res, 0, 0, 0);
        for (i = 0; i < BIRTHSIM_VOLTAGES_N; ++i) c->U[i][l] = U[i];
        for (i = 0; i < BIRTHSIM_FLOWS_N; ++i) c->q_sat[i][l] = q_sat[i];
    }
    {   /* the anti-windup stage: the force integrators' rates held where they wind into a limit */
        const double *arg[6];
        double *res[2];
        arg[0] = c->xi_rate[0]; arg[1] = c->dq_dxi[0]; arg[2] = c->q_req[0]; arg[3] = c->q_sat[0];
        arg[4] = c->meas[0]; arg[5] = c->pc[0];
        res[0] = c->xi_dot[0]; res[1] = c->aw[0];
        (ex ? BL_K(anti_windup) : BL_K(anti_windup_fast))(arg, res, ex);
    }
    for (i = 0; i < BIRTHSIM_XI_N; ++i)
        for (l = 0; l < BIRTHSIM_LANES_N; ++l) c->xi_next[i][l] = c->xi[i][l] + tc * c->xi_dot[i][l];
    for (s = 0; s < n_sub; ++s) {
        const double *arg[5];
        double *res[1];
        if (c->fw_uniform) BL_K(forward)(c);
        else for (l = 0; l < BIRTHSIM_LANES_N; ++l) {
            double U[BIRTHSIM_VOLTAGES_N], P[BIRTHSIM_STATE_G_P_N], q[BIRTHSIM_FLOWS_N];
            const double *a[3];
            double *r[1];
            for (i = 0; i < BIRTHSIM_VOLTAGES_N; ++i) U[i] = c->U[i][l];
            for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i) P[i] = c->x[BIRTHSIM_STATE_G_P + i][l];
            a[0] = U; a[1] = P; a[2] = c->map_plant[l];
            r[0] = q;
            birthsim_vmap_forward(a, r, 0, 0, 0);
            for (i = 0; i < BIRTHSIM_FLOWS_N; ++i) c->q[i][l] = q[i];
        }
        arg[0] = c->x[0]; arg[1] = c->q[0]; arg[2] = c->fext[0]; arg[3] = c->h; arg[4] = c->pp[0];
        res[0] = c->x_next[0];
        step(arg, res, ex);
        memcpy(c->x, c->x_next, sizeof c->x);
    }
}

#undef BL_K
#undef BL_F
#undef BL_MVEC
#undef BL_MVEC2
#undef BL_EACH1
#undef BL_EACH2
#undef BL_VEC1
#undef BL_VEC2
#undef BL_DEF_MVEC1
#undef BL_DEF_LIBM1
#undef BL_DEF_LIBM2
