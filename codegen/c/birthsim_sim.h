/* birthsim closed-loop simulation driver: see birthsim_sim.c. */
#ifndef BIRTHSIM_SIM_H
#define BIRTHSIM_SIM_H

#include "birthsim_gen.h"

struct birthsim_sensors_s;
struct birthsim_estimator_s;

#define BIRTHSIM_OK 0
#define BIRTHSIM_DIVERGED 1
#define BIRTHSIM_EVAL_FAILED 2
#define BIRTHSIM_BAD_ARGS 3
#define BIRTHSIM_NO_ESTIMATE 4   /* with sensing: the estimator has no finite meas (tracker pose without IKM) */
#define BIRTHSIM_OUT_OF_MODEL 5  /* the state left what the plant model covers (birthsim_sim.c model_ok) */
#define BIRTHSIM_STIFF_FRICTION 6  /* imex: the friction mode at the plant's pose is too fast for the step
                                     (h lambda > BIRTHSIM_IMEX_FRICTION_H_LAMBDA_MAX; birthsim_sim.c friction_too_fast) */

/* the plant's integrators (birthsim_simulate_with) */
#define BIRTHSIM_INTEGRATOR_RK4 0   /* plant_step: classical RK4, valve flows held over each step (0.1 ms) */
#define BIRTHSIM_INTEGRATOR_IMEX 1  /* plant_step_imex: ROS2, implicit in the mechanics (one step per period) */

/* Content hash of the sources this library was generated from (hex). */
const char *birthsim_hash(void);
/* Number of doubles in one log row of birthsim_simulate. */
int birthsim_log_width(void);

/* The signature of every generated function. */
typedef int (*birthsim_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);

/*
 * The plant step of parameter vector p_plant's friction law (entry friction_lugre, models/params.py):
 * birthsim_plant_step_lugre if it is 1, else birthsim_plant_step_eq9.  Each evaluates its own law
 * only, with the numbers of birthsim_plant_step (which evaluates both and picks one by the
 * parameter); the driver calls the one of the run.
 */
birthsim_fn birthsim_plant_step_fn(const double *p_plant);

/*
 * Evaluate generated function f n times: call k reads input i at in[i] + k * in_stride[i]
 * (stride 0: the same input for every call, e.g. the parameters) and writes output j at
 * out[j] + k * out_stride[j].  One foreign call for a whole batch.
 */
int birthsim_map(birthsim_fn f, long n, int n_in, const long *in_stride, const double *const *in,
                 int n_out, const long *out_stride, double *const *out);

/*
 * Advance the plant alone by n_sub RK4 steps of h seconds with voltages U (4) and the
 * end-effector force fext (layout force) held; x (layout state) in/out; map_plant the plant's
 * packed valve map (birthsim_vmap.h).  For real-time rig models.
 */
int birthsim_plant_advance(long n_sub, double h, const double *p_plant, const double *map_plant,
                           double *x, const double *U, const double *fext);

/*
 * Closed-loop run of n_periods control periods of n_sub plant steps of h seconds.
 * controller: a C id of birthsim_controllers.h (BIRTHSIM_CONTROLLER_*).  x (layout
 * state) and xi (layout xi) are the initial plant and controller states and hold the
 * final ones on return.  ref (n_periods x BIRTHSIM_REF_N), sched (n_periods x
 * BIRTHSIM_SCHED_N), fext (n_periods x BIRTHSIM_FORCE_N) are row-major, one row per
 * period; log (n_periods x BIRTHSIM_LOG_N, layout log) receives one row per period.
 * sense_cfg (layout sense) with sensors and est (birthsim_sense.h, initialised by the
 * caller, carried across calls): the rig's sensing between plant and controller; all
 * three NULL: the controller sees the exact state.  map_plant and map_ctl: the packed valve
 * maps of the plant's valves and of the controller's inverse (birthsim_vmap.h; checked,
 * BIRTHSIM_BAD_ARGS if unusable).
 */
int birthsim_simulate(int controller, long n_periods, long n_sub, double h,
                      const double *p_plant, const double *p_ctl,
                      const double *map_plant, const double *map_ctl,
                      double *x, double *xi,
                      const double *ref, const double *sched, const double *fext,
                      const double *sense_cfg, struct birthsim_sensors_s *sensors,
                      struct birthsim_estimator_s *est,
                      double *log, long *n_done);

/*
 * birthsim_simulate with the plant's integrator chosen: BIRTHSIM_INTEGRATOR_RK4 (what
 * birthsim_simulate does) or BIRTHSIM_INTEGRATOR_IMEX (n_sub steps of plant_step_imex; h up to
 * the control period).  BIRTHSIM_BAD_ARGS for an unknown integrator, and for IMEX with a
 * sensing configuration (the rig's plant is advanced by RK4 inside birthsim_sense.c).  With IMEX, after
 * every control period h lambda of the friction mode at rest at the plant's pose (lambda the largest
 * eigenvalue of M(q)^-1 diag(F_ci / v_sgn + F_vi), closed form) is held to
 * BIRTHSIM_IMEX_FRICTION_H_LAMBDA_MAX: beyond, the run stops with BIRTHSIM_STIFF_FRICTION, x the state
 * that exceeded it and *n_done the periods logged.
 */
int birthsim_simulate_with(int integrator, int controller, long n_periods, long n_sub, double h,
                           const double *p_plant, const double *p_ctl,
                           const double *map_plant, const double *map_ctl,
                           double *x, double *xi,
                           const double *ref, const double *sched, const double *fext,
                           const double *sense_cfg, struct birthsim_sensors_s *sensors,
                           struct birthsim_estimator_s *est,
                           double *log, long *n_done);

#endif
