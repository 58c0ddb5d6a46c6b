/*
 * The plant FMU's model (see fmu_common.h for the hooks): the plant of the native
 * simulator, birthsim_sim.c advance (birthsim_plant_step, RK4 of eqs. 5, 8-11 with the
 * LuGre bristles split off, valve flows of the map held over a step) with the voltages U
 * and the force fext held over a communication step, and its checks (plant_ok: finite,
 * positive pressures and temperatures, strokes; model_ok: what the plant model covers,
 * models/layout.py MODEL_*), here with the element and the bound in the message.
 *
 * Initial state as birthsim.sim.initial_state: at rest at (init.x_c, init.y_c) through the
 * inverse kinematics (eq. 4), inside the workspace, the four chambers at init.P, init.T.
 */
#include <math.h>
#include <string.h>

#include "fmu_common.h"

static const int MEAS_FROM_STATE[BIRTHSIM_MEAS_N] = BIRTHSIM_MEAS_FROM_STATE;
static const char *STATE_NAMES[BIRTHSIM_STATE_N] = FMU_STATE_NAMES;           /* layout state */

/* the state elements that are not measured (locals, in layout order: the block "rest") */
static int rest_index(int k)
{
    int i, j, n = 0;
    for (i = 0; i < BIRTHSIM_STATE_N; ++i) {
        int measured = 0;
        for (j = 0; j < BIRTHSIM_MEAS_N; ++j) measured |= MEAS_FROM_STATE[j] == i;
        if (!measured && n++ == k) return i;
    }
    return -1;
}

static fmu_status eval(fmu_inst *c, int (*f)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int),
                       const char *what)
{
    if (f(c->arg, c->res, c->iw, c->w, 0)) {
        fmu_log(c, FMU_ERROR, "%s: the generated function failed", what);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* outputs from the state: meas, the end-effector position (eqs. 3, 10), the rest of the state */
static fmu_status publish(fmu_inst *c)
{
    double *pos = c->r + FMU_VR_R_POS;
    int i;
    for (i = 0; i < BIRTHSIM_MEAS_N; ++i) c->r[FMU_VR_R_MEAS + i] = c->x[MEAS_FROM_STATE[i]];
    for (i = 0; i < BIRTHSIM_STATE_N - BIRTHSIM_MEAS_N; ++i) c->r[FMU_VR_R_REST + i] = c->x[rest_index(i)];
    c->arg[0] = c->x + BIRTHSIM_STATE_G_Q; c->arg[1] = FMU_P(c);
    c->res[0] = pos;
    if (eval(c, birthsim_fkm, "forward kinematics") != FMU_OK) return FMU_ERROR;
    c->dirty = 0;
    return FMU_OK;
}

/* birthsim_sim.c plant_ok and model_ok, naming the element and the bound */
static fmu_status check_state(fmu_inst *c)
{
    const double *p = FMU_P(c);
    const double P_lo = c->map[BIRTHSIM_VMAP_H_P_LO] * (1.0 - BIRTHSIM_MODEL_P_TOL);
    const double P_hi = c->map[BIRTHSIM_VMAP_H_P_HI] * (1.0 + BIRTHSIM_MODEL_P_TOL);
    const double stroke[2] = {p[BIRTHSIM_P_L1], p[BIRTHSIM_P_L2]};
    int i;
    for (i = 0; i < BIRTHSIM_STATE_N; ++i) {
        if (!isfinite(c->x[i])) {
            fmu_log(c, FMU_ERROR, "t = %.6g s: the plant diverged: %s = %g", c->t, STATE_NAMES[i], c->x[i]);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < BIRTHSIM_STATE_G_Q_N; ++i) {
        double y = c->x[BIRTHSIM_STATE_G_Q + i];
        if (fabs(y) > BIRTHSIM_STROKE_FACTOR * stroke[i]) {
            fmu_log(c, FMU_ERROR, "t = %.6g s: the plant diverged: |%s| = %g m is beyond %g strokes (%g m)", c->t,
                    STATE_NAMES[BIRTHSIM_STATE_G_Q + i], fabs(y), BIRTHSIM_STROKE_FACTOR,
                    BIRTHSIM_STROKE_FACTOR * stroke[i]);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i) {
        double P = c->x[BIRTHSIM_STATE_G_P + i];
        if (P < P_lo || P > P_hi) {
            fmu_log(c, FMU_ERROR, "t = %.6g s: out of the model: %s = %.6g Pa is outside the valve map's pressures "
                    "[%.6g, %.6g] Pa", c->t, STATE_NAMES[BIRTHSIM_STATE_G_P + i], P, P_lo, P_hi);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < BIRTHSIM_STATE_G_T_N; ++i) {
        double T = c->x[BIRTHSIM_STATE_G_T + i];
        if (T < BIRTHSIM_MODEL_T_MIN || T > BIRTHSIM_MODEL_T_MAX) {
            fmu_log(c, FMU_ERROR, "t = %.6g s: out of the model: %s = %.6g K is outside [%g, %g] K (constant heat "
                    "capacities)", c->t, STATE_NAMES[BIRTHSIM_STATE_G_T + i], T, BIRTHSIM_MODEL_T_MIN,
                    BIRTHSIM_MODEL_T_MAX);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < BIRTHSIM_STATE_G_QDOT_N; ++i) {
        double v = c->x[BIRTHSIM_STATE_G_QDOT + i];
        if (fabs(v) > BIRTHSIM_MODEL_V_MAX) {
            fmu_log(c, FMU_ERROR, "t = %.6g s: out of the model: |%s| = %.6g m/s is above %g m/s", c->t,
                    STATE_NAMES[BIRTHSIM_STATE_G_QDOT + i], fabs(v), BIRTHSIM_MODEL_V_MAX);
            return FMU_ERROR;
        }
    }
    return FMU_OK;
}

fmu_status model_initialize(fmu_inst *c)
{
    const double *init = c->r + FMU_VR_R_INIT;      /* x_c, y_c, P, T (codegen/fmu SETTINGS) */
    double margins[BIRTHSIM_WORKSPACE_MARGINS_N];
    static const char *MARGIN[BIRTHSIM_WORKSPACE_MARGINS_N] = FMU_WORKSPACE_MARGIN_NAMES;
    int i;
    if (fmu_check_consistency(c) || fmu_load_map(c)) return FMU_ERROR;
    memset(c->x, 0, sizeof c->x);
    c->arg[0] = init; c->arg[1] = FMU_P(c);
    c->res[0] = c->x + BIRTHSIM_STATE_G_Q;
    if (eval(c, birthsim_ikm, "inverse kinematics") != FMU_OK) return FMU_ERROR;
    c->arg[0] = c->x + BIRTHSIM_STATE_G_Q; c->arg[1] = FMU_P(c);
    c->res[0] = margins;
    if (eval(c, birthsim_workspace_margins, "workspace margins") != FMU_OK) return FMU_ERROR;
    for (i = 0; i < BIRTHSIM_WORKSPACE_MARGINS_N; ++i) {
        if (!(margins[i] >= 0.0)) {
            fmu_log(c, FMU_ERROR, "initial position (init.x_c, init.y_c) = (%g, %g) m is outside the workspace: %s",
                    init[0], init[1], MARGIN[i]);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < BIRTHSIM_STATE_G_P_N; ++i) c->x[BIRTHSIM_STATE_G_P + i] = init[2];
    for (i = 0; i < BIRTHSIM_STATE_G_T_N; ++i) c->x[BIRTHSIM_STATE_G_T + i] = init[3];
    if (check_state(c) != FMU_OK) return FMU_ERROR;
    c->ready = 1;
    return publish(c);
}

fmu_status model_outputs(fmu_inst *c) { return publish(c); }

fmu_status model_step(fmu_inst *c, double H)
{
    const double dt = c->r[FMU_VR_R_DT];
    double h = dt, x_next[BIRTHSIM_STATE_N];
    long n = (long)floor(H / dt + 0.5), s;
    /* the native run's sub-steps exactly when H is a whole number of plant steps, else n equal steps <= dt */
    if (n < 1 || fabs((double)n * dt - H) > 1e-9 * H) {
        n = (long)ceil(H / dt);
        h = H / (double)n;
    }
    for (s = 0; s < n; ++s) {
        c->arg[0] = c->x; c->arg[1] = c->r + FMU_VR_R_U; c->arg[2] = c->r + FMU_VR_R_FEXT; c->arg[3] = &h;
        c->arg[4] = c->map; c->arg[5] = FMU_P(c);
        c->res[0] = x_next;
        if (eval(c, birthsim_plant_step, "plant step") != FMU_OK) return FMU_ERROR;
        memcpy(c->x, x_next, sizeof x_next);
    }
    c->t += H;                  /* for the messages of check_state; fmi2DoStep sets the time again */
    if (check_state(c) != FMU_OK) return FMU_ERROR;
    return publish(c);
}
