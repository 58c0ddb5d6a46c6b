/*
 * The simulated DAQ board of the worked example (docs/deploy.md, "Putting the controller on a
 * rig"): what stands in for the lab's hardware.  It is NOT what a user writes.
 *
 * A real board is a set of registers the loop's driver reads and writes (memory-mapped, or
 * behind a vendor's library); here the registers are a struct, and sim_board_run() is the
 * hardware's own life between two ticks: the valves follow the DAC set-points, the plant moves
 * under an external force, the pressure ADCs and the tracker convert.  The plant, the spool lag
 * and the sensors are those of `python -m birthsim.rig` (birthsim_rig_tick of
 * generated/birthsim_sense.c, the same call rt/rigsim.py SimulatedRig makes), with its settings
 * (rt/config.py RigConfig) exported by export_setup.py.
 *
 * The board keeps the safety contract on its own: set-points clamped to [u_min, u_max], and the
 * valves in the safe state (u_safe, every valve closed) when the outputs are disabled, when a
 * set-point is not finite, and when no set-point was strobed for command_timeout seconds (its
 * watchdog), whatever the loop does.  (The rig's interlocks, rt/safety.py RigGuard, are not
 * simulated here.)
 */
#ifndef SIM_BOARD_H
#define SIM_BOARD_H

#include <stdint.h>

#include "birthsim_sense.h"
#include "birthsim_sizes.h"

#define SIM_BOARD_OUT_ENABLE 1u      /* ctrl bit: drive the DACs' set-points (else the safe state) */

/* The board's registers, as a driver sees them. */
typedef struct {
    /* inputs, updated by the board at each conversion */
    volatile uint32_t scan;          /* conversion counter (increments with every new scan) */
    volatile double t_scan;          /* s, when the scan was taken (the loop's clock: the board is synchronised) */
    volatile double t_rig;           /* s, the board's own clock at the scan */
    volatile double adc[4];          /* V, the pressure sensors' outputs, V_p1 V_n1 V_p2 V_n2 */
    volatile double pose[2];         /* m, the tracker's end-effector pose x_m, y_m */
    volatile double tracker_age;     /* s, that pose's age at the scan */
    volatile long tracker_seq;       /* the tracker's sample counter */
    volatile uint32_t status;        /* BIRTHSIM_RT_RIG_* flags (safe, command timeout, diverged) */
    /* outputs, written by the driver */
    volatile double dac[4];          /* V, the valve set-points U_p1 U_n1 U_p2 U_n2 */
    volatile uint32_t ctrl;          /* SIM_BOARD_OUT_ENABLE */
    volatile uint32_t strobe;        /* incremented by the driver after each write: feeds the watchdog */
} sim_board_regs;

typedef struct {
    sim_board_regs regs;
    /* the simulated world (export_setup.py) */
    double *rig_sense, *p_plant, *map_plant, *force;
    double x[BIRTHSIM_STATE_N];
    double period, plant_step, command_timeout, u_safe, u_min, u_max;
    long n_sub, n_force;
    birthsim_sensors *sensors;
    double t0, last_strobe_t, F[2];
    uint32_t last_strobe;
    long ticks;
    int started, diverged;
} sim_board;

/* The board from export_setup.py's rig part; 0, or -1 if the sensors cannot be set up. */
int sim_board_init(sim_board *b, const double *rig_sense, const double *p_plant, const double *map_plant,
                   const double *x0, const double *force, long n_force, double period, long n_sub,
                   double plant_step, double command_timeout, double u_safe, double u_min, double u_max,
                   uint64_t seed);
/* The hardware's time passes up to `now` (s, the loop's clock): whole board ticks. */
void sim_board_run(sim_board *b, double now);

#endif
