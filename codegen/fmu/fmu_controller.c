/*
 * The controller FMU's model (see fmu_common.h for the hooks): one evaluation per control
 * period of the law of models/controller_table.py chosen by the parameter `controller`, as
 * birthsim_sim.c birthsim_simulate does it: inputs meas (layout meas), ref (layout ref),
 * sched (layout sched), the integrators xi, the controller's valve map and parameters;
 * outputs U, xi_dot and the internals (z, u_AT, q_req, q_sat, gains, F_hat, the anti-windup flags aw).
 *
 * The outputs are the law of the inputs at the same instant (direct feedthrough): they are
 * evaluated when read after an input changed.  A doStep of H advances the integrators by
 * forward Euler with the rates of that evaluation, xi += H xi_dot (birthsim_simulate:
 * xi += Tc xi_dot), so a master that sets meas, ref and sched, reads U, and steps both
 * FMUs by the control period runs the native simulator's loop.
 */
#include <math.h>
#include <string.h>

#include "fmu_common.h"
#include "birthsim_controllers.h"

typedef int (*law_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
static const law_fn CONTROLLERS[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_FUNCTIONS;

fmu_status model_initialize(fmu_inst *c)
{
    int i;
    if (fmu_check_consistency(c) || fmu_load_map(c)) return FMU_ERROR;
    for (i = 0; i < BIRTHSIM_XI_N; ++i) c->xi[i] = c->r[FMU_VR_R_INIT + i];
    c->ready = 1;
    c->dirty = 1;
    return model_outputs(c);
}

fmu_status model_outputs(fmu_inst *c)
{
    const int id = c->i[FMU_VR_I_CONTROLLER];
    int i;
    if (id < 0 || id >= BIRTHSIM_N_CONTROLLERS) {     /* the Integer's bounds are checked when it is set */
        fmu_log(c, FMU_ERROR, "controller = %d is not a controller id [0, %d]", id, BIRTHSIM_N_CONTROLLERS - 1);
        return FMU_ERROR;
    }
    c->arg[0] = c->r + FMU_VR_R_MEAS; c->arg[1] = c->r + FMU_VR_R_REF; c->arg[2] = c->r + FMU_VR_R_SCHED;
    c->arg[3] = c->xi; c->arg[4] = c->map; c->arg[5] = FMU_P(c);
    c->res[0] = c->r + FMU_VR_R_U; c->res[1] = c->xi_dot; c->res[2] = c->r + FMU_VR_R_Z;
    c->res[3] = c->r + FMU_VR_R_U_AT; c->res[4] = c->r + FMU_VR_R_Q_REQ; c->res[5] = c->r + FMU_VR_R_Q_SAT;
    c->res[6] = c->r + FMU_VR_R_GAINS; c->res[7] = c->r + FMU_VR_R_F_HAT; c->res[8] = c->r + FMU_VR_R_AW;
    if (CONTROLLERS[id](c->arg, c->res, c->iw, c->w, 0)) {
        fmu_log(c, FMU_ERROR, "t = %.6g s: the controller's generated function failed", c->t);
        return FMU_ERROR;
    }
    for (i = 0; i < BIRTHSIM_VOLTAGES_N; ++i) {
        if (!isfinite(c->r[FMU_VR_R_U + i])) {
            fmu_log(c, FMU_ERROR, "t = %.6g s: the controller's voltage %d is %g (meas or ref outside what the law "
                    "covers)", c->t, i + 1, c->r[FMU_VR_R_U + i]);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < BIRTHSIM_XI_N; ++i) c->r[FMU_VR_R_XI + i] = c->xi[i];
    c->dirty = 0;
    return FMU_OK;
}

fmu_status model_step(fmu_inst *c, double H)
{
    int i;
    /* fmi2DoStep has brought the outputs (and xi_dot) up to date with the inputs */
    for (i = 0; i < BIRTHSIM_XI_N; ++i) c->xi[i] += H * c->xi_dot[i];
    c->dirty = 1;
    return FMU_OK;
}
