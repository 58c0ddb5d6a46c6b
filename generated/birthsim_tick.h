/*
 * birthsim tick: one period of the hardware control loop, in C (hand-written; copied into
 * generated/ by codegen).  Everything the loop does inside a tick is here, once:
 *
 *   - the watchdog: sensor timeout (or no datagram since the start), malformed datagrams (held packet_fault_hold), delayed
 *     datagrams, a stale tracker, non-finite values, pressure outputs out of range, pressures
 *     out of [p_min, p_max], the rig's own fault flags, an estimate near a stroke end, a
 *     tracker pose without inverse kinematics;
 *   - the supervisor: fault bits (kinds and bit order of FAULT_KINDS, models/layout.py),
 *     the state machine WAIT -> RUN <-> SAFE -> STOP, latching, reset, auto_recover; an arming
 *     after arm_after of healthy data and arm_samples datagrams received in a row with no fault
 *     (a loop that receives none never arms: a timeout fault, variant 1);
 *   - the pressure line (volts -> Pa abs) and the tare of the sensor offsets before arming;
 *   - the estimator (birthsim_estimate of birthsim_sense.c), F_pneu (eq. 8), K_pneu (eq. 15);
 *   - the reference: C^3 septic moves of the Cartesian target and of K_pneud, mapped to the
 *     joints by the generated joint_reference (eqs. 4, 22); the arming move from the measured
 *     position;
 *   - the controller (BIRTHSIM_CONTROLLER_FUNCTIONS), its voltages clamped to [u_min, u_max],
 *     the integrators xi += T xi_dot over the periods since the last tick that ran;
 *   - the commands set / ref / reset / safe, each applied or refused: the reference path is
 *     checked against the workspace (IKM, workspace_margins) and the controller's tuning
 *     (eq. 64, or the controller's own margins) at path_points points.
 *
 * The caller (the shell: Python's rt/control_loop.py, a C real-time program, a
 * microcontroller's timer interrupt) does the I/O, parses and authenticates commands, keeps
 * the clock, formats messages and logs.  The tick never reads a clock, allocates, prints or
 * calls the operating system: every time comes in as a number.
 *
 * Vectors (doubles, layouts of models/layout.py; offsets BIRTHSIM_<LAYOUT>_<NAME> of
 * birthsim_sizes.h, each element documented there with its unit):
 *   tick_cfg   the loop's settings                         BIRTHSIM_TICK_CFG_N
 *   tick_in    the tick's time and the newest sensor sample BIRTHSIM_TICK_IN_N
 *   tick_cmd   at most one decoded command                  BIRTHSIM_TICK_CMD_N
 *   tick_out   state, faults with their numbers, command result, set-points, estimate,
 *              reference, controller internals              BIRTHSIM_TICK_OUT_N
 *   tick_event the events of the tick, in order             BIRTHSIM_TICK_EVENT_N each,
 *              at most BIRTHSIM_TICK_EVENTS_MAX
 * Codes (also birthsim_sizes.h): BIRTHSIM_FAULT_<KIND> (bit index), BIRTHSIM_LOOP_<STATE>,
 * BIRTHSIM_TICK_CMD_<KIND>, BIRTHSIM_TICK_RESULT_<R>, BIRTHSIM_TICK_CHECK_<C>,
 * BIRTHSIM_TICK_WHY_<W>, BIRTHSIM_TICK_EV_<TYPE>.
 *
 * The state is opaque: allocate birthsim_tick_state_size() bytes once (aligned for a
 * double), then birthsim_tick_init().  Units SI; pressures absolute.
 */
#ifndef BIRTHSIM_TICK_H
#define BIRTHSIM_TICK_H

#include "birthsim_gen.h"
#include "birthsim_sizes.h"

/* What the tick reads and never writes; the arrays are the caller's and must outlive the state.
 * p and valve_map go to the generated functions as they are: casadi_real (double, unless a
 * float32 build defines casadi_real as float). */
typedef struct {
    const double *loop;            /* layout tick_cfg */
    const double *sense;           /* layout sense: the estimator's settings (birthsim_sense.h) */
    const casadi_real *p;          /* controller parameters, BIRTHSIM_P_N (models/params.py) */
    const casadi_real *valve_map;  /* the controller's packed valve map (birthsim_vmap_layout.h) */
} birthsim_tick_cfg;

/* Opaque; its size is birthsim_tick_state_size(). */
typedef struct birthsim_tick_state_s birthsim_tick_state;

/* Bytes to allocate for the state. */
long birthsim_tick_state_size(void);

/*
 * Start a loop: state WAIT, the target and schedule of cfg->loop, the estimator reset, no
 * sample seen.  Returns 0, or BIRTHSIM_BAD_ARGS (birthsim_sim.h) for a configuration the
 * tick cannot serve (a controller id out of the table, period <= 0, path_points outside
 * [2, BIRTHSIM_TICK_PATH_MAX]).
 */
int birthsim_tick_init(const birthsim_tick_cfg *cfg, birthsim_tick_state *st);

/*
 * One tick.  in: layout tick_in; cmd: layout tick_cmd (NULL or kind 0: no command); out:
 * layout tick_out (every element written); events: BIRTHSIM_TICK_EVENTS_MAX records of
 * layout tick_event (out[N_EVENTS] of them written; may be NULL).  In the order of the
 * Python loop: packet faults, the new sample judged, the watchdog, the estimate, the
 * command, the controller, the supervisor (and the arming move on entering RUN), the
 * integrators.  Returns the fault bits of the tick (>= 0), or -1 for NULL arguments.
 */
int birthsim_tick(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *in, const double *cmd,
                  double *out, double *events);

/*
 * A fault the shell found outside the tick (kind: BIRTHSIM_FAULT_INTERNAL, an exception in
 * its own code) at loop time t: applied to the supervisor as a tick of its own; out and
 * events as for birthsim_tick (only state, faults and events are meaningful; U is the safe
 * state).  Returns the fault bits.
 */
int birthsim_tick_fault(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, int kind, double t,
                        double *out, double *events);

/*
 * A command applied between ticks (a shell serving more than one command a tick, or a test):
 * as in birthsim_tick, but against the faults of the last tick.  out: its cmd_* elements and
 * the state (the rest NaN); events as for birthsim_tick.  Returns the tick_out cmd_result.
 */
int birthsim_tick_command(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *cmd, double t,
                          double *out, double *events);

/* The loop ends: state STOP; returns the state before (the shell logs the transition). */
int birthsim_tick_stop(birthsim_tick_state *st);

#endif
