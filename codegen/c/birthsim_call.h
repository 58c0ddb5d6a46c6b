/*
 * birthsim_call.h: generated functions called from hand-written C (hand-written; copied into
 * generated/ by codegen).  Included by birthsim_tick.c and birthsim_sense.c, each after it defines
 * FN_SZ(k): the largest work size of kind k (ARG, RES, IW, W) of the generated functions it calls,
 * from their per-function sizes in birthsim_gen.h (<name>_SZ_<k>), not the library's largest
 * (BIRTHSIM_SZ_*: the plant's step, over a megabyte), for the work arrays are on the stack of
 * every call.
 *
 * The callers' numbers are double; what goes into or comes out of a generated function is
 * casadi_real (float in a float32 build, the parameters too), converted at the call.  In a double
 * build the conversions are copies: the results are those of passing the doubles.
 */
#ifndef BIRTHSIM_CALL_H
#define BIRTHSIM_CALL_H

#include "birthsim_sim.h"

#define MAX2(a, b) ((a) > (b) ? (a) : (b))
#define SZ_ARG MAX2(FN_SZ(ARG), 1)
#define SZ_RES MAX2(FN_SZ(RES), 1)
#define SZ_IW MAX2(FN_SZ(IW), 1)
#define SZ_W MAX2(FN_SZ(W), 1)

static inline void to_c(casadi_real *dst, const double *src, int n) {
    int i;
    for (i = 0; i < n; ++i) dst[i] = (casadi_real)src[i];
}

static inline void from_c(double *dst, const casadi_real *src, int n) {
    int i;
    for (i = 0; i < n; ++i) dst[i] = (double)src[i];
}

/* f(args..., p) -> res...: one call with the work arrays on this stack */
static inline int call(birthsim_fn f, const casadi_real *const *args, int n_in, casadi_real *const *res, int n_res) {
    casadi_int iw[SZ_IW];
    casadi_real w[SZ_W];
    const casadi_real *arg[SZ_ARG];
    casadi_real *r[SZ_RES];
    int i;
    for (i = 0; i < n_in; ++i) arg[i] = args[i];
    for (i = 0; i < n_res; ++i) r[i] = res[i];
    return f(arg, r, iw, w, 0);
}

#endif
