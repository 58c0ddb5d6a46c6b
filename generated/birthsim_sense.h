/*
 * birthsim sensing: the rig's sensor chain and the loop's state estimator, in C
 * (hand-written; copied into generated/ by codegen).  One implementation, used by
 *
 *   - the simulator (birthsim_simulate with a sensing configuration: the controller sees
 *     what a rig would give it),
 *   - the simulated rig (python -m birthsim.rig: birthsim_rig_tick, one call per rig tick),
 *   - the control loop (python -m birthsim.loop: birthsim_estimate, one call per tick).
 *
 * The configuration is one vector of doubles, layout "sense" (models/layout.py; offsets
 * BIRTHSIM_SENSE_* of birthsim_sizes.h, packed by src/birthsim/sensing.py from its
 * settings tables).  The two states below are plain structs owned by the caller
 * (allocate birthsim_sensors_size() / birthsim_estimator_size() bytes once); nothing here
 * allocates, and every random draw comes from the struct's own generator, so the same
 * seed gives the same run bit for bit.
 *
 * Times are seconds on the caller's clock; pressures absolute Pa; voltages V.
 */
#ifndef BIRTHSIM_SENSE_H
#define BIRTHSIM_SENSE_H

#include <stdint.h>

#include "birthsim_gen.h"

/* Tracker samples in flight (taken, not yet delivered): latency * rate + 1 at most, with the
 * bounds of the settings (latency <= 0.1 s, rate <= 1000 Hz) 101; one more for margin. */
#define BIRTHSIM_TRACKER_FIFO 128

/* The tracker's static-accuracy field (birthsim_sense.c, "tracker"): at most this many cosine
 * terms per axis (the setting tr_acc_terms, Tracker.accuracy_terms, is bounded by it). */
#define BIRTHSIM_TRACKER_FIELD_MAX 64
/* Points per side of the grid over the box (tr_box_*) on which the field is scaled to its RMS
 * (tr_acc_rms): a spacing of 1/40 of the box, a tenth of the shortest correlation length the
 * settings allow over the default box (Tracker.accuracy_length >= 0.02 m over 0.13 m). */
#define BIRTHSIM_TRACKER_FIELD_GRID 41

/* xoshiro256** (Blackman and Vigna, 2018) seeded through splitmix64; normals by Box-Muller. */
typedef struct {
    uint64_t s[4];
    int has_spare;
    double spare;
} birthsim_rng;

/* The rig's sensors and valves: what the hardware adds between the plant and the loop. */
typedef struct birthsim_sensors_s {
    birthsim_rng rng;
    double t;                                  /* rig clock, s */
    double spool[4];                           /* valve spool states, as set-points (V) */
    double p_offset[4];                        /* static offset of each pressure sensor (V) */
    double p_gain[4];                          /* its span error, fraction of the span */
    double p_nonlin[4];                        /* its nonlinearity (BFSL), fraction of the span */
    double p_hyst[4];                          /* its hysteresis half-width, fraction of the span */
    double p_z[4];                             /* its hysteresis state in [-1, 1] (+1: pressure rising) */
    double p_u[4];                             /* the gauge pressure / span of its last reading */
    int p_read;                                /* a reading was taken (p_u holds one) */
    int tr_terms;                              /* cosine terms of the tracker's field, per axis */
    double tr_field[2][BIRTHSIM_TRACKER_FIELD_MAX][3];  /* per axis, per term: w_x, w_y (rad/m), phase (rad) */
    double tr_field_amp[2], tr_field_mean[2];  /* per axis: amplitude (m) and workspace mean (m) */
    double tr_next;                            /* next tracker sampling instant (s) */
    int fifo_head, fifo_n;                     /* samples taken, waiting for their latency */
    double fifo_t[BIRTHSIM_TRACKER_FIFO];
    double fifo_pose[BIRTHSIM_TRACKER_FIFO][2];
    double tr_t;                               /* the delivered sample: when it was taken (s) */
    double tr_pose[2];                         /* its pose x_c, y_c (m), noise included */
    long tr_seq;                               /* samples delivered so far (0: the initial one) */
} birthsim_sensors;

/* Predictions kept by the Kalman estimator, to fuse a sample at the time it was taken:
 * at least tr_latency / control period + 1 (0.1 s at 1 kHz: 101). */
#define BIRTHSIM_EST_HISTORY 128

/* The loop's estimate of meas (layout meas) from tracker poses and pressures. */
typedef struct birthsim_estimator_s {
    int init;                                  /* a first sample was fused */
    long seq;                                  /* tracker counter of the last sample fused (-1: none) */
    double t;                                  /* time of the state (s) */
    double t_sample;                           /* time of the last sample fused (s) */
    double y[2], v[2];                         /* alpha-beta: piston positions (m), velocities (m/s) */
    double y_meas[2];                          /* IKM of the last sample (m) */
    double p_tare[4];                          /* pressure sensor offsets found at rest (V; 0: none) */
    double x[6];                               /* Kalman: y1, y2 (m), v1, v2 (m/s), d1, d2 (m/s^2) */
    double cov[6][6];                          /* Kalman: its covariance */
    int h_head, h_n;                           /* Kalman: the last predictions, oldest first */
    double h_t[BIRTHSIM_EST_HISTORY];
    double h_x[BIRTHSIM_EST_HISTORY][6];
    double h_cov[BIRTHSIM_EST_HISTORY][6][6];
    double h_P[BIRTHSIM_EST_HISTORY][4];       /* the pressures each prediction used (Pa) */
} birthsim_estimator;

/* The static-accuracy error of the tracker at the pose pos (x_c, y_c, m): err (2, m), a function
 * of the position only (the same pose gives the same error at any time). */
void birthsim_tracker_field(const birthsim_sensors *s, const double *pos, double *err);

/*
 * What birthsim_sensors_init drew, for checks against a reference (tests/test_sensing.py):
 * out[0:4] offsets (V), [4:8] span errors, [8:12] nonlinearities, [12:16] hysteresis half-widths
 * (fractions of the span), [16:18] the field's amplitudes, [18:20] its means (m), then per axis
 * and term w_x, w_y, phase: 20 + 6 * tr_terms values.  Returns the number written.
 */
long birthsim_sensors_draws(const birthsim_sensors *s, double *out);

/* Bytes to allocate for the two states (for callers that cannot include this header). */
long birthsim_sensors_size(void);
long birthsim_estimator_size(void);

/*
 * Start the sensors at rig time 0 with the plant at x (layout state): spools closed at
 * cfg[U_CLOSED], per-sensor offsets, span errors, nonlinearities and hysteresis drawn, the
 * tracker's static-accuracy field drawn (these from a generator of their own, same seed) and
 * scaled over the box, the tracker's first sample taken from x and counted as delivered (the
 * tracker ran before t = 0).  Returns BIRTHSIM_BAD_ARGS if the configuration cannot be served
 * (the tracker's samples in flight exceed the FIFO, more field terms than
 * BIRTHSIM_TRACKER_FIELD_MAX, an empty box or a correlation length that is not positive).
 */
int birthsim_sensors_init(birthsim_sensors *s, const double *cfg, uint64_t seed,
                          const double *p_plant, const double *x);

/*
 * One rig interval of dt = n_sub * h seconds: the valves follow the set-points U_cmd
 * (first-order spool lag tau_valve of p_plant, solved exactly; the plant receives the
 * spool's mean over the interval), the plant advances n_sub RK4 steps with the force
 * fext held, the rig clock advances, the tracker samples and delivers.  On divergence
 * the state keeps its value from before the interval (the last physical one) and the
 * return is BIRTHSIM_DIVERGED.  U_applied (4, may be NULL) receives the voltages the plant saw.
 * map_plant: the plant's packed valve map (birthsim_vmap.h).
 */
int birthsim_rig_advance(birthsim_sensors *s, const double *cfg, long n_sub, double h,
                         const double *p_plant, const double *map_plant, double *x, const double *U_cmd,
                         const double *fext, double *U_applied);

/*
 * Read the sensors at the rig clock: the four pressure outputs (V: span error,
 * nonlinearity, hysteresis, offset, noise, clipping, ADC quantization) and the delivered tracker sample (pose, its age s->t - tr_t,
 * its counter).
 */
void birthsim_sensors_read(birthsim_sensors *s, const double *cfg, const double *p_plant, const double *x,
                           double *volts, double *pose, double *age, long *seq);

/* One rig tick: birthsim_rig_advance, then birthsim_sensors_read (one foreign call). */
int birthsim_rig_tick(birthsim_sensors *s, const double *cfg, long n_sub, double h,
                      const double *p_plant, const double *map_plant, double *x, const double *U_cmd,
                      const double *fext, double *U_applied, double *volts, double *pose, double *age, long *seq);

/* Absolute pressures (Pa) from the sensor outputs (V): the inverse of the sensor's line, after
 * subtracting the offsets e found at rest (birthsim_tare). */
void birthsim_pressure_pa(const birthsim_estimator *e, const double *cfg, double P_atm, const double *volts,
                          double *P);

/* Zero the pressure sensors: average n readings with the chambers vented (at P_atm, the plant
 * not advanced) and keep each sensor's offset from the line in e (what a rig does before
 * it opens the valves).  The rig clock does not move; the readings draw the sensors' noise. */
void birthsim_tare(birthsim_sensors *s, birthsim_estimator *e, const double *cfg, const double *p_plant,
                   const double *x, long n);

/* Forget everything: the next sample starts the estimator again. */
void birthsim_estimator_reset(birthsim_estimator *e);

/*
 * The controller's meas (layout meas) at time t from the pressures P (Pa, 4) and, if
 * pose is not NULL, a tracker sample (pose, taken at t_meas, counter seq; a counter
 * already fused is ignored).  The sample's pistons, IKM of the pose, go to q_sample (2,
 * may be NULL; NaN outside the workspace, and then the sample is not fused).  meas is
 * NaN until a first sample was fused.  Returns 1 if meas is finite, else 0.  p_ctl (the
 * controller's parameters, BIRTHSIM_P_N) goes to the generated functions as it is: casadi_real
 * (double, unless a float32 build defines casadi_real as float, as birthsim_tick_cfg's p).
 */
int birthsim_estimate(birthsim_estimator *e, const double *cfg, const casadi_real *p_ctl,
                      const double *pose, double t_meas, long seq, double t, const double *P,
                      double *meas, double *q_sample);

#endif
