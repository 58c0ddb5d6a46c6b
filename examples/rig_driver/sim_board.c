/* The simulated DAQ board of the worked example: see sim_board.h (not what a user writes). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "birthsim_rt_proto.h"
#include "sim_board.h"

int sim_board_init(sim_board *b, const double *rig_sense, const double *p_plant, const double *map_plant,
                   const double *x0, const double *force, long n_force, double period, long n_sub,
                   double plant_step, double command_timeout, double u_safe, double u_min, double u_max,
                   uint64_t seed)
{
    double volts[4], pose[2], age;
    long seq;
    int i;
    memset(b, 0, sizeof *b);
    b->rig_sense = (double *)rig_sense;
    b->p_plant = (double *)p_plant;
    b->map_plant = (double *)map_plant;
    b->force = (double *)force;
    b->n_force = n_force;
    memcpy(b->x, x0, sizeof b->x);
    b->period = period;
    b->n_sub = n_sub;
    b->plant_step = plant_step;
    b->command_timeout = command_timeout;
    b->u_safe = u_safe;
    b->u_min = u_min;
    b->u_max = u_max;
    b->sensors = malloc((size_t)birthsim_sensors_size());
    if (b->sensors == NULL || birthsim_sensors_init(b->sensors, rig_sense, seed, p_plant, b->x) != 0)
        return -1;
    /* power-up: outputs disabled, the valves in the safe state, a first scan */
    for (i = 0; i < 4; i++)
        b->regs.dac[i] = u_safe;
    birthsim_sensors_read(b->sensors, rig_sense, p_plant, b->x, volts, pose, &age, &seq);
    for (i = 0; i < 4; i++)
        b->regs.adc[i] = volts[i];
    b->regs.pose[0] = pose[0];
    b->regs.pose[1] = pose[1];
    b->regs.tracker_age = age;
    b->regs.tracker_seq = seq;
    b->regs.status = BIRTHSIM_RT_RIG_SAFE;
    b->regs.scan = 1;
    return 0;
}

void sim_board_run(sim_board *b, double now)
{
    double U[4], U_applied[4], volts[4], pose[2], age, fext[2] = {0.0, 0.0};
    long seq, target, i;
    int j, safe;
    uint32_t flags;
    if (!b->started) {                      /* the board's clock starts with the loop's first tick */
        b->started = 1;
        b->t0 = now;
        b->last_strobe_t = now;
        b->regs.t_scan = now;
    }
    if (b->regs.strobe != b->last_strobe) {
        b->last_strobe = b->regs.strobe;
        b->last_strobe_t = now;
    }
    target = (long)floor((now - b->t0) / b->period + 1e-9);
    for (i = b->ticks; i < target; i++) {
        double t_mid = ((double)i + 0.5) * b->period;
        flags = 0;
        safe = !(b->regs.ctrl & SIM_BOARD_OUT_ENABLE) || b->diverged;
        if (b->t0 + t_mid - b->last_strobe_t > b->command_timeout) {     /* the board's watchdog */
            safe = 1;
            flags |= BIRTHSIM_RT_RIG_CMD_TIMEOUT;
        }
        for (j = 0; j < 4; j++)              /* a non-finite set-point is refused: the safe state */
            if (!isfinite(b->regs.dac[j]))
                safe = 1;
        for (j = 0; j < 4; j++) {
            double u = b->regs.dac[j];
            U[j] = safe ? b->u_safe : u < b->u_min ? b->u_min : u > b->u_max ? b->u_max : u;  /* clamp */
        }
        if (safe)
            flags |= BIRTHSIM_RT_RIG_SAFE;
        if (b->n_force > 0) {                /* the external force at mid-tick, held (rigsim.SimulatedRig) */
            long f = i < b->n_force ? i : b->n_force - 1;
            fext[0] = b->force[2 * f];
            fext[1] = b->force[2 * f + 1];
        }
        if (birthsim_rig_tick(b->sensors, b->rig_sense, b->n_sub, b->plant_step, b->p_plant, b->map_plant, b->x, U,
                              fext, U_applied, volts, pose, &age, &seq) != 0)
            b->diverged = 1;                 /* the plant kept its last physical state */
        if (b->diverged)
            flags |= BIRTHSIM_RT_RIG_DIVERGED | BIRTHSIM_RT_RIG_SAFE;
        b->F[0] = fext[0];
        b->F[1] = fext[1];
        /* the conversion at the end of the board tick */
        for (j = 0; j < 4; j++)
            b->regs.adc[j] = volts[j];
        b->regs.pose[0] = pose[0];
        b->regs.pose[1] = pose[1];
        b->regs.tracker_age = age;
        b->regs.tracker_seq = seq;
        b->regs.t_rig = (double)(i + 1) * b->period;
        b->regs.t_scan = b->t0 + b->regs.t_rig;
        b->regs.status = flags;
        b->regs.scan++;
    }
    b->ticks = target > b->ticks ? target : b->ticks;
}
