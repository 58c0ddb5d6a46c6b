/*
 * birthsim closed-loop simulation driver (hand-written; copied into generated/ by codegen).
 *
 * One call runs a whole fixed-step closed-loop simulation inside C: per control period
 * the controller (backstepping or impedance, generated) is evaluated once on the
 * measurements, its two integrator states are advanced by forward Euler, and the
 * plant (generated RK4 step) is advanced n_sub sub-steps with the voltages and the
 * external force held (zero-order hold); birthsim_simulate_with chooses the plant's integrator
 * (RK4, or the linearly implicit plant_step_imex for one step per control period).  All buffers are on the stack, sized at
 * generation time (birthsim_sizes.h); nothing is allocated.
 *
 * Valve maps are run-time data (birthsim_vmap.h): map_plant is the plant's (its valves'
 * flows), map_ctl the controller's (the inverse it applies); either may be any map the
 * runtime packed, the two apart.
 *
 * With a sensing configuration (birthsim_sense.h) the controller sees what a rig gives
 * it: pressures through the sensor chain, positions and velocities estimated from
 * tracker samples, and the plant receives the valves' spool response; without one (NULL)
 * it sees the exact state (the paper's simulations).
 *
 * A run whose state leaves what the plant model covers (a chamber pressure outside the
 * valve map's grid, a temperature or a piston speed beyond the bounds of models/layout.py
 * MODEL_*) stops with status BIRTHSIM_OUT_OF_MODEL.
 *
 * The run stops early, with status BIRTHSIM_DIVERGED, as soon as the plant state is not
 * finite or leaves its physical range (pressure or temperature non-positive, or a
 * piston beyond BIRTHSIM_STROKE_FACTOR times its stroke); *n_done then counts the
 * periods that were logged.
 *
 * With the linearly implicit step, a run whose pose puts the friction mode beyond the step's cap
 * (h lambda > BIRTHSIM_IMEX_FRICTION_H_LAMBDA_MAX, friction_too_fast) stops with status
 * BIRTHSIM_STIFF_FRICTION: the check before the run reads the reference only, and a push can carry
 * the pistons to a smaller M11.
 */
#include <math.h>
#include <string.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_controllers.h"
#include "birthsim_sim.h"
#include "birthsim_sense.h"
#include "birthsim_vmap.h"

typedef birthsim_fn bsm_fn;

/* the controllers by C id (models/controller_table.py), and where meas reads the state */
static const bsm_fn CONTROLLERS[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_FUNCTIONS;
static const int MEAS_FROM_STATE[BIRTHSIM_MEAS_N] = BIRTHSIM_MEAS_FROM_STATE;

const char *birthsim_hash(void) { return BIRTHSIM_HASH; }

/* inside what the plant model covers: pressures in the plant's valve map's grid, temperatures, speeds */
static int model_ok(const double *x, const double *map_plant) {
    const double P_lo = map_plant[BIRTHSIM_VMAP_H_P_LO] * (1.0 - BIRTHSIM_MODEL_P_TOL);
    const double P_hi = map_plant[BIRTHSIM_VMAP_H_P_HI] * (1.0 + BIRTHSIM_MODEL_P_TOL);
    int i;
    for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i) {
        const double P = x[BIRTHSIM_STATE_G_P + i];
        if (P < P_lo || P > P_hi) return 0;
    }
    for (i = 0; i < BIRTHSIM_STATE_G_T_N; ++i) {
        const double T = x[BIRTHSIM_STATE_G_T + i];
        if (T < BIRTHSIM_MODEL_T_MIN || T > BIRTHSIM_MODEL_T_MAX) return 0;
    }
    for (i = 0; i < BIRTHSIM_STATE_G_QDOT_N; ++i)
        if (fabs(x[BIRTHSIM_STATE_G_QDOT + i]) > BIRTHSIM_MODEL_V_MAX) return 0;
    return 1;
}
int birthsim_log_width(void) { return BIRTHSIM_LOG_N; }

static int plant_ok(const double *x, const double *p_plant) {
    int i;
    for (i = 0; i < BIRTHSIM_STATE_N; ++i)
        if (!isfinite(x[i])) return 0;
    for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i)
        if (x[BIRTHSIM_STATE_G_P + i] <= 0.0) return 0;
    for (i = 0; i < BIRTHSIM_STATE_G_T_N; ++i)
        if (x[BIRTHSIM_STATE_G_T + i] <= 0.0) return 0;
    if (fabs(x[BIRTHSIM_STATE_Y1]) > BIRTHSIM_STROKE_FACTOR * p_plant[BIRTHSIM_P_L1]) return 0;
    if (fabs(x[BIRTHSIM_STATE_Y2]) > BIRTHSIM_STROKE_FACTOR * p_plant[BIRTHSIM_P_L2]) return 0;
    return 1;
}

int birthsim_map(bsm_fn f, long n, int n_in, const long *in_stride, const double *const *in,
                 int n_out, const long *out_stride, double *const *out)
{
    casadi_int iw[BIRTHSIM_SZ_IW];
    casadi_real w[BIRTHSIM_SZ_W];
    const casadi_real *arg[BIRTHSIM_SZ_ARG];
    casadi_real *res[BIRTHSIM_SZ_RES];
    long k;
    int i;
    if (n < 0 || n_in > BIRTHSIM_SZ_ARG || n_out > BIRTHSIM_SZ_RES) return BIRTHSIM_BAD_ARGS;
    for (k = 0; k < n; ++k) {
        for (i = 0; i < n_in; ++i) arg[i] = in[i] + k * in_stride[i];
        for (i = 0; i < n_out; ++i) res[i] = out[i] + k * out_stride[i];
        if (f(arg, res, iw, w, 0)) return BIRTHSIM_EVAL_FAILED;
    }
    return BIRTHSIM_OK;
}

/* lambda of the friction mode at rest at the pose of x (1/s): the largest eigenvalue of M(q)^-1 diag(d1, d2),
 * d_i = F_ci / v_sgn + F_vi, in closed form (the 2x2 characteristic polynomial; birthsim.sim.friction_rate is
 * the same formula on the same generated mass matrix) */
static double friction_rate(const double *x, const double *p_plant,
                            const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w)
{
    const double d1 = p_plant[BIRTHSIM_P_F_C1] / p_plant[BIRTHSIM_P_V_SGN] + p_plant[BIRTHSIM_P_F_V1];
    const double d2 = p_plant[BIRTHSIM_P_F_C2] / p_plant[BIRTHSIM_P_V_SGN] + p_plant[BIRTHSIM_P_F_V2];
    double q[2], M[4], m12, det_M, half_tr, disc;
    q[0] = x[BIRTHSIM_STATE_Y1]; q[1] = x[BIRTHSIM_STATE_Y2];
    arg[0] = q; arg[1] = p_plant; res[0] = M;
    if (birthsim_mass_matrix(arg, res, iw, w, 0)) return NAN;
    m12 = 0.5 * (M[1] + M[2]);                   /* column-major 2x2 */
    det_M = M[0] * M[3] - m12 * m12;
    half_tr = 0.5 * (M[3] * d1 + M[0] * d2) / det_M;
    disc = half_tr * half_tr - d1 * d2 / det_M;
    return half_tr + sqrt(disc > 0.0 ? disc : 0.0);
}

/* the imex step's friction cap exceeded at the pose of x (NaN counts as exceeded) */
static int friction_too_fast(double h, const double *x, const double *p_plant,
                             const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w)
{
    return !(h * friction_rate(x, p_plant, arg, res, iw, w) <= BIRTHSIM_IMEX_FRICTION_H_LAMBDA_MAX);
}

bsm_fn birthsim_plant_step_fn(const double *p_plant) {
    return p_plant[BIRTHSIM_P_FRICTION_LUGRE] > 0.5 ? birthsim_plant_step_lugre : birthsim_plant_step_eq9;
}

/* the plant step of an integrator (BIRTHSIM_INTEGRATOR_*) for the run's friction law, chosen once per
 * run; NULL for an unknown integrator.  Every step has the signature of plant_step
 * (x, U, F_cart, h, valve_map, p) -> x_next */
static bsm_fn integrator_step(int integrator, const double *p_plant) {
    switch (integrator) {
    case BIRTHSIM_INTEGRATOR_RK4: return birthsim_plant_step_fn(p_plant);
    case BIRTHSIM_INTEGRATOR_IMEX:   /* LuGre: the step of both laws (the Python side refuses LuGre with imex) */
        return p_plant[BIRTHSIM_P_FRICTION_LUGRE] > 0.5 ? birthsim_plant_step_imex : birthsim_plant_step_imex_eq9;
    default: return NULL;
    }
}

/* n_sub steps of the plant with the step of an integrator, U and fext held; x in/out.  Shared by both
 * entry points. */
static int advance_with(bsm_fn step, long n_sub, double h, const double *p_plant, const double *map_plant, double *x,
                        const double *U, const double *fext,
                        const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w)
{
    double x_next[BIRTHSIM_STATE_N];
    long s;
    for (s = 0; s < n_sub; ++s) {
        arg[0] = x; arg[1] = U; arg[2] = fext; arg[3] = &h; arg[4] = map_plant; arg[5] = p_plant;
        res[0] = x_next;
        if (step(arg, res, iw, w, 0)) return BIRTHSIM_EVAL_FAILED;
        memcpy(x, x_next, sizeof x_next);
    }
    return BIRTHSIM_OK;
}

static int advance(long n_sub, double h, const double *p_plant, const double *map_plant, double *x,
                   const double *U, const double *fext,
                   const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w)
{
    return advance_with(birthsim_plant_step_fn(p_plant), n_sub, h, p_plant, map_plant, x, U, fext, arg, res, iw, w);
}

int birthsim_plant_advance(long n_sub, double h, const double *p_plant, const double *map_plant,
                           double *x, const double *U, const double *fext)
{
    casadi_int iw[BIRTHSIM_SZ_IW];
    casadi_real w[BIRTHSIM_SZ_W];
    const casadi_real *arg[BIRTHSIM_SZ_ARG];
    casadi_real *res[BIRTHSIM_SZ_RES];
    int status;
    if (n_sub < 1 || !(h > 0.0) || birthsim_vmap_check(map_plant)) return BIRTHSIM_BAD_ARGS;
    status = advance(n_sub, h, p_plant, map_plant, x, U, fext, arg, res, iw, w);
    if (status) return status;
    if (!plant_ok(x, p_plant)) return BIRTHSIM_DIVERGED;
    return model_ok(x, map_plant) ? BIRTHSIM_OK : BIRTHSIM_OUT_OF_MODEL;
}

int birthsim_simulate(int controller, long n_periods, long n_sub, double h,
                      const double *p_plant, const double *p_ctl,
                      const double *map_plant, const double *map_ctl,
                      double *x, double *xi,
                      const double *ref, const double *sched, const double *fext,
                      const double *sense_cfg, birthsim_sensors *sensors, birthsim_estimator *est,
                      double *log, long *n_done)
{
    return birthsim_simulate_with(BIRTHSIM_INTEGRATOR_RK4, controller, n_periods, n_sub, h, p_plant, p_ctl,
                                  map_plant, map_ctl, x, xi, ref, sched, fext, sense_cfg, sensors, est, log, n_done);
}

int birthsim_simulate_with(int integrator, int controller, long n_periods, long n_sub, double h,
                           const double *p_plant, const double *p_ctl,
                           const double *map_plant, const double *map_ctl,
                           double *x, double *xi,
                           const double *ref, const double *sched, const double *fext,
                           const double *sense_cfg, birthsim_sensors *sensors, birthsim_estimator *est,
                           double *log, long *n_done)
{
    const bsm_fn step = integrator_step(integrator, p_plant);
    casadi_int iw[BIRTHSIM_SZ_IW];
    casadi_real w[BIRTHSIM_SZ_W];
    const casadi_real *arg[BIRTHSIM_SZ_ARG];
    casadi_real *res[BIRTHSIM_SZ_RES];
    double meas[BIRTHSIM_MEAS_N], xi_dot[BIRTHSIM_XI_N];
    double tc = h * (double)n_sub;
    bsm_fn ctl;
    long k;
    int i;

    *n_done = 0;
    if (n_periods < 0 || n_sub < 1 || !(h > 0.0)) return BIRTHSIM_BAD_ARGS;
    /* the rig's sensing advances the plant by its own RK4 step (birthsim_rig_advance) */
    if (!step || (sense_cfg && integrator != BIRTHSIM_INTEGRATOR_RK4)) return BIRTHSIM_BAD_ARGS;
    if (controller < 0 || controller >= BIRTHSIM_N_CONTROLLERS) return BIRTHSIM_BAD_ARGS;
    if (sense_cfg && (!sensors || !est)) return BIRTHSIM_BAD_ARGS;
    if (birthsim_vmap_check(map_plant) || birthsim_vmap_check(map_ctl)) return BIRTHSIM_BAD_ARGS;
    ctl = CONTROLLERS[controller];
    for (k = 0; k < n_periods; ++k) {
        double *row = log + k * BIRTHSIM_LOG_N;
        const double *ref_k = ref + k * BIRTHSIM_REF_N, *sched_k = sched + k * BIRTHSIM_SCHED_N;
        const double *f_k = fext + k * BIRTHSIM_FORCE_N;
        if (sense_cfg) {
            /* what a rig gives: the sensors read, the estimator's positions and velocities */
            double volts[BIRTHSIM_MEAS_G_P_N], P[BIRTHSIM_MEAS_G_P_N], pose[2], age;
            long seq;
            birthsim_sensors_read(sensors, sense_cfg, p_plant, x, volts, pose, &age, &seq);
            birthsim_pressure_pa(est, sense_cfg, p_ctl[BIRTHSIM_P_P_ATM], volts, P);
            if (!birthsim_estimate(est, sense_cfg, p_ctl, pose, sensors->tr_t, seq, sensors->t, P, meas, NULL))
                return BIRTHSIM_NO_ESTIMATE;
        } else {
            /* the exact state: positions, velocities, four pressures */
            for (i = 0; i < BIRTHSIM_MEAS_N; ++i) meas[i] = x[MEAS_FROM_STATE[i]];
        }
        /* the controller writes its outputs straight into the log row (layout log) */
        arg[0] = meas; arg[1] = ref_k; arg[2] = sched_k; arg[3] = xi; arg[4] = map_ctl; arg[5] = p_ctl;
        res[0] = row + BIRTHSIM_LOG_G_U; res[1] = xi_dot; res[2] = row + BIRTHSIM_LOG_G_Z;
        res[3] = row + BIRTHSIM_LOG_G_U_AT; res[4] = row + BIRTHSIM_LOG_G_Q_REQ; res[5] = row + BIRTHSIM_LOG_G_Q_SAT;
        res[6] = row + BIRTHSIM_LOG_G_GAINS; res[7] = row + BIRTHSIM_LOG_G_F_HAT; res[8] = row + BIRTHSIM_LOG_G_AW;
        if (ctl(arg, res, iw, w, 0)) return BIRTHSIM_EVAL_FAILED;
        /* log the period: state at its start and the integrators the controller used */
        memcpy(row + BIRTHSIM_LOG_G_X, x, sizeof(double) * BIRTHSIM_STATE_N);
        memcpy(row + BIRTHSIM_LOG_G_XI, xi, sizeof(double) * BIRTHSIM_XI_N);
        memcpy(row + BIRTHSIM_LOG_G_MEAS, meas, sizeof meas);
        for (i = 0; i < BIRTHSIM_XI_N; ++i) xi[i] += tc * xi_dot[i];
        if (sense_cfg) {
            int status = birthsim_rig_advance(sensors, sense_cfg, n_sub, h, p_plant, map_plant, x,
                                              row + BIRTHSIM_LOG_G_U, f_k, NULL);
            *n_done = k + 1;
            if (status) return status;
            continue;
        }
        if (advance_with(step, n_sub, h, p_plant, map_plant, x, row + BIRTHSIM_LOG_G_U, f_k, arg, res, iw, w))
            return BIRTHSIM_EVAL_FAILED;
        *n_done = k + 1;
        if (!plant_ok(x, p_plant)) return BIRTHSIM_DIVERGED;
        if (!model_ok(x, map_plant)) return BIRTHSIM_OUT_OF_MODEL;
        if (integrator == BIRTHSIM_INTEGRATOR_IMEX && friction_too_fast(h, x, p_plant, arg, res, iw, w))
            return BIRTHSIM_STIFF_FRICTION;
    }
    return BIRTHSIM_OK;
}
