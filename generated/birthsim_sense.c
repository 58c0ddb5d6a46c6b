/*
 * birthsim sensing: the rig's sensor chain and the loop's estimator.  See birthsim_sense.h.
 *
 * Sensor models (docs/NOTES.md section 3; the configuration's elements, layout "sense"):
 *   - valve spool: first order, time constant tau_valve of the plant's parameters
 *     (NOTES 1, Festo's 115 Hz); over an interval of held set-point U it is solved exactly,
 *     s(t+dt) = U + (s - U) a, a = exp(-dt/tau), and the plant receives its mean
 *     U + (s - U) (tau/dt) (1 - a);
 *   - pressure chain (Honeywell 40PC100G2A, NOTES 3): with u = (P - P_atm) / span the
 *     gauge pressure as a fraction of the span,
 *         V = v_zero + v_span (u (1 + g) + n N(u) - h z H(u)) + offset + noise,
 *     per sensor drawn once: the span error g uniform within +/- p_span_err, the
 *     nonlinearity n within +/- p_nonlin, the hysteresis half-width h in [0, p_hyst], the
 *     offset within +/- p_accuracy * v_span.  N(u) = 6 u^2 - 6 u + 1 is the residual of a
 *     quadratic bow from its best straight line over the span (BFSL, as the datasheet
 *     specifies nonlinearity: |N| <= 1 on [0, 1]); H(u) = 4 u (1 - u) closes the hysteresis
 *     loop at both ends of the span (1 at mid-span); z in [-1, 1] is a Duhem state that
 *     follows the sign of the pressure's change over a width p_hyst_w of the span,
 *     solved exactly between readings: z <- s + (z - s) exp(-|du| / p_hyst_w), s = sgn(du),
 *     so a rising pressure reads low and a falling one high (the output lags).  White
 *     noise of p_noise RMS, clipped at the amplifier's saturation, quantized by the ADC's
 *     lsb (round to nearest).  A vented tare (u = 0: N = 1, H = 0) removes the offset and
 *     n N(0), not g, not the rest of N, not the hysteresis;
 *   - tracker (Trackstar, NOTES 3): the pose sampled every tr_period on the first rig
 *     instant at or after each sampling instant, plus the static-accuracy error e(pos) of
 *     the true pose, plus white noise of tr_noise RMS per axis (the resolution), delivered
 *     tr_latency later with its measurement time.  The static error, per axis a,
 *         e_a(pos) = A_a (sum_k cos(w_ak . pos + phi_ak) - m_a),
 *     is a random Fourier-feature field (Rahimi and Recht, 2007): w_ak ~ N(0, I / L^2) with
 *     L = tr_acc_len, phi_ak ~ U(0, 2 pi), tr_acc_terms terms, drawn at init (with the
 *     pressure sensors' span errors, nonlinearities, hysteresis) from a generator of its
 *     own; in expectation its covariance is exp(-r^2 / (2 L^2)) (smooth: its slope has an
 *     RMS of A / L per direction).  m_a is its mean and A_a scales its RMS to
 *     tr_acc_rms, both over a BIRTHSIM_TRACKER_FIELD_GRID^2 grid on the box
 *     [tr_box_x_lo, tr_box_x_hi] x [tr_box_y_lo, tr_box_y_hi] (the mean is what a
 *     registration of the tracker's frame to the robot's removes).  A function of the
 *     position only: a pose held still reads a constant error, not noise.
 *
 * Estimators (src/birthsim/rt/estimator.py has the derivations):
 *   est_kind 0, alpha-beta: per joint a constant-velocity tracker whose two poles sit at
 *     r = exp(-w dt), w = 2 pi est_bandwidth, dt the interval between samples:
 *     alpha = 1 - r^2, beta = (1 - r)^2.  A sample taken at t_m corrects the prediction at
 *     t_m; between samples, and to the tick's time, the estimate is extrapolated at its
 *     velocity (so the latency is compensated).
 *   est_kind 1, Kalman: an extended Kalman filter on x = (y1, y2, v1, v2, d1, d2).  Every
 *     call predicts to its time with the acceleration the measured pressures explain
 *     (generated est_accel: eq. 5 with the controller's friction, models/estimation.py) plus
 *     d, the acceleration nothing measured explains (the external force above all), a
 *     random walk; the velocity is stepped linearly implicitly because the smoothed
 *     Coulomb friction is stiff near rest.  A sample taken at t_m updates the estimate kept
 *     for t_m, and the predictions since are replayed with the pressures they used, so the
 *     tracker's latency costs nothing but the replay.  Noise: sigma_pos per axis of the
 *     pose (seen in joint space through the IKM's Jacobian), q_acc on the velocity, q_dist
 *     on d (white, per square-root second).
 */
#include <math.h>
#include <string.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_sim.h"
#include "birthsim_sense.h"

#define CFG(name) cfg[BIRTHSIM_SENSE_##name]
#define TWO_PI 6.283185307179586476925286766559

long birthsim_sensors_size(void) { return (long)sizeof(birthsim_sensors); }
long birthsim_estimator_size(void) { return (long)sizeof(birthsim_estimator); }

/* ---------------------------------------------------------------- random numbers */
static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t splitmix64(uint64_t *z) {
    uint64_t r = (*z += 0x9e3779b97f4a7c15ULL);
    r = (r ^ (r >> 30)) * 0xbf58476d1ce4e5b9ULL;
    r = (r ^ (r >> 27)) * 0x94d049bb133111ebULL;
    return r ^ (r >> 31);
}

static void rng_seed(birthsim_rng *g, uint64_t seed) {
    int i;
    for (i = 0; i < 4; ++i) g->s[i] = splitmix64(&seed);
    g->has_spare = 0;
    g->spare = 0.0;
}

static uint64_t rng_next(birthsim_rng *g) {
    uint64_t *s = g->s;
    const uint64_t r = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3];
    s[2] ^= t; s[3] = rotl(s[3], 45);
    return r;
}

/* uniform on [0, 1) with 53 random bits */
static double rng_uniform(birthsim_rng *g) { return (double)(rng_next(g) >> 11) * 0x1.0p-53; }

/* standard normal (Box-Muller, the second value kept for the next call) */
static double rng_normal(birthsim_rng *g) {
    double u1, u2, r;
    if (g->has_spare) { g->has_spare = 0; return g->spare; }
    do u1 = rng_uniform(g); while (u1 <= 0.0);
    u2 = rng_uniform(g);
    r = sqrt(-2.0 * log(u1));
    g->spare = r * sin(TWO_PI * u2);
    g->has_spare = 1;
    return r * cos(TWO_PI * u2);
}

/* ---------------------------------------------------------------- generated functions */
/* the work sizes of the generated functions called here (birthsim_call.h) */
#define FN_SZ(k) MAX2(MAX2(birthsim_fkm_SZ_##k, birthsim_ikm_SZ_##k), \
                      MAX2(birthsim_jacobian_SZ_##k, birthsim_est_accel_SZ_##k))
#include "birthsim_call.h"

/* f(in0 (2), p) -> out (n_out): the kinematics (fkm, ikm, jacobian) */
static int eval2(birthsim_fn f, const double *in0, const casadi_real *p, double *out, int n_out) {
    casadi_real in_c[2], out_c[4];
    const casadi_real *args[2];
    casadi_real *res[1];
    int rc;
    to_c(in_c, in0, 2);
    args[0] = in_c; args[1] = p; res[0] = out_c;
    rc = call(f, args, 2, res, 1);
    from_c(out, out_c, n_out);
    return rc;
}

/* ---------------------------------------------------------------- the tracker's static field */
/* sum_k cos(w_k . pos + phi_k) of axis a, without amplitude and mean */
static double field_raw(const birthsim_sensors *s, int a, double x, double y) {
    double sum = 0.0;
    int k;
    for (k = 0; k < s->tr_terms; ++k)
        sum += cos(s->tr_field[a][k][0] * x + s->tr_field[a][k][1] * y + s->tr_field[a][k][2]);
    return sum;
}

void birthsim_tracker_field(const birthsim_sensors *s, const double *pos, double *err) {
    int a;
    for (a = 0; a < 2; ++a)
        err[a] = s->tr_field_amp[a] == 0.0 ? 0.0
                 : s->tr_field_amp[a] * (field_raw(s, a, pos[0], pos[1]) - s->tr_field_mean[a]);
}

/* the static errors of a run: the pressure sensors' span errors, nonlinearities and hysteresis,
 * then the tracker's field (its terms, each axis scaled to tr_acc_rms over the box, mean removed),
 * from a generator of their own: the offsets and the noise keep the draws they had before these
 * models (with their bounds at 0 the sensors read bit for bit as then) */
static void static_init(birthsim_sensors *s, const double *cfg, uint64_t seed) {
    birthsim_rng g;
    const int n = BIRTHSIM_TRACKER_FIELD_GRID;
    const double x0 = CFG(TR_BOX_X_LO), x1 = CFG(TR_BOX_X_HI), y0 = CFG(TR_BOX_Y_LO), y1 = CFG(TR_BOX_Y_HI);
    int a, k, i, j;
    /* the stream: the seed's first splitmix64 output, xor a fixed odd constant (PCG's multiplier,
     * any odd 64-bit pattern does): distinct from the main stream's state, the same for a seed */
    rng_seed(&g, splitmix64(&seed) ^ 0x5851f42d4c957f2dULL);
    for (i = 0; i < 4; ++i) s->p_gain[i] = (2.0 * rng_uniform(&g) - 1.0) * CFG(P_SPAN_ERR);
    for (i = 0; i < 4; ++i) s->p_nonlin[i] = (2.0 * rng_uniform(&g) - 1.0) * CFG(P_NONLIN);
    for (i = 0; i < 4; ++i) s->p_hyst[i] = rng_uniform(&g) * CFG(P_HYST);
    s->tr_terms = (int)CFG(TR_ACC_TERMS);
    for (a = 0; a < 2; ++a) {
        double sum = 0.0, sum2 = 0.0, mean, var;
        for (k = 0; k < s->tr_terms; ++k) {
            s->tr_field[a][k][0] = rng_normal(&g) / CFG(TR_ACC_LEN);
            s->tr_field[a][k][1] = rng_normal(&g) / CFG(TR_ACC_LEN);
            s->tr_field[a][k][2] = TWO_PI * rng_uniform(&g);
        }
        for (i = 0; i < n; ++i)
            for (j = 0; j < n; ++j) {
                const double f = field_raw(s, a, x0 + (x1 - x0) * i / (n - 1.0), y0 + (y1 - y0) * j / (n - 1.0));
                sum += f;
                sum2 += f * f;
            }
        mean = sum / ((double)n * n);
        var = sum2 / ((double)n * n) - mean * mean;
        s->tr_field_mean[a] = mean;
        s->tr_field_amp[a] = CFG(TR_ACC_RMS) > 0.0 && var > 0.0 ? CFG(TR_ACC_RMS) / sqrt(var) : 0.0;
    }
}

long birthsim_sensors_draws(const birthsim_sensors *s, double *out) {
    long m = 0;
    int i, a, k;
    for (i = 0; i < 4; ++i) out[m++] = s->p_offset[i];
    for (i = 0; i < 4; ++i) out[m++] = s->p_gain[i];
    for (i = 0; i < 4; ++i) out[m++] = s->p_nonlin[i];
    for (i = 0; i < 4; ++i) out[m++] = s->p_hyst[i];
    for (a = 0; a < 2; ++a) out[m++] = s->tr_field_amp[a];
    for (a = 0; a < 2; ++a) out[m++] = s->tr_field_mean[a];
    for (a = 0; a < 2; ++a)
        for (k = 0; k < s->tr_terms; ++k)
            for (i = 0; i < 3; ++i) out[m++] = s->tr_field[a][k][i];
    return m;
}

static void measure_pose(birthsim_sensors *s, const double *cfg, const double *p_plant, const double *x,
                         double *pose) {
    double q[2] = {x[BIRTHSIM_STATE_Y1], x[BIRTHSIM_STATE_Y2]};
    casadi_real p_c[BIRTHSIM_P_N];               /* the rig's parameters are double (birthsim_sim.h) */
    to_c(p_c, p_plant, BIRTHSIM_P_N);
    double err[2];
    if (eval2(birthsim_fkm, q, p_c, pose, 2)) { pose[0] = pose[1] = NAN; return; }
    birthsim_tracker_field(s, pose, err);
    pose[0] += err[0] + CFG(TR_NOISE) * rng_normal(&s->rng);
    pose[1] += err[1] + CFG(TR_NOISE) * rng_normal(&s->rng);
}

/* ---------------------------------------------------------------- the rig's sensors */
int birthsim_sensors_init(birthsim_sensors *s, const double *cfg, uint64_t seed,
                          const double *p_plant, const double *x) {
    int i;
    if (!(CFG(TR_PERIOD) > 0.0) || !(CFG(TR_LATENCY) >= 0.0)
        || CFG(TR_LATENCY) / CFG(TR_PERIOD) + 2.0 > (double)BIRTHSIM_TRACKER_FIFO
        || !(CFG(TR_ACC_TERMS) >= 1.0 && CFG(TR_ACC_TERMS) <= (double)BIRTHSIM_TRACKER_FIELD_MAX)
        || !(CFG(TR_ACC_LEN) > 0.0) || !(CFG(TR_BOX_X_HI) > CFG(TR_BOX_X_LO))
        || !(CFG(TR_BOX_Y_HI) > CFG(TR_BOX_Y_LO)) || !(CFG(P_HYST_W) >= 0.0))
        return BIRTHSIM_BAD_ARGS;
    memset(s, 0, sizeof *s);
    rng_seed(&s->rng, seed);
    for (i = 0; i < 4; ++i) s->spool[i] = CFG(U_CLOSED);
    for (i = 0; i < 4; ++i) s->p_offset[i] = (2.0 * rng_uniform(&s->rng) - 1.0) * CFG(P_ACCURACY) * CFG(P_V_SPAN);
    static_init(s, cfg, seed);
    measure_pose(s, cfg, p_plant, x, s->tr_pose);
    s->tr_t = -CFG(TR_LATENCY);
    s->tr_next = 0.0;
    s->tr_seq = 0;
    return BIRTHSIM_OK;
}

static void valves(birthsim_sensors *s, const double *cfg, const double *p_plant, const double *U, double dt,
                   double *mean) {
    const double tau = p_plant[BIRTHSIM_P_TAU_VALVE];
    int i;
    if (CFG(SPOOL) != 0.0 && tau > 0.0) {
        const double a = exp(-dt / tau), m = (tau / dt) * (1.0 - a);
        for (i = 0; i < 4; ++i) {
            mean[i] = U[i] + (s->spool[i] - U[i]) * m;
            s->spool[i] = U[i] + (s->spool[i] - U[i]) * a;
        }
    } else {
        for (i = 0; i < 4; ++i) mean[i] = s->spool[i] = U[i];
    }
}

/* the tracker at the rig clock s->t: take a sample if one is due, deliver those past their latency */
static void tracker(birthsim_sensors *s, const double *cfg, const double *p_plant, const double *x) {
    const double eps = 1e-9;              /* s: a sampling instant on a tick counts as reached */
    if (s->t + eps >= s->tr_next) {
        int tail = (s->fifo_head + s->fifo_n) % BIRTHSIM_TRACKER_FIFO;
        if (s->fifo_n == BIRTHSIM_TRACKER_FIFO) {            /* cannot happen within the bounds: drop the oldest */
            s->fifo_head = (s->fifo_head + 1) % BIRTHSIM_TRACKER_FIFO;
            --s->fifo_n;
        }
        s->fifo_t[tail] = s->t;
        measure_pose(s, cfg, p_plant, x, s->fifo_pose[tail]);
        ++s->fifo_n;
        s->tr_next += CFG(TR_PERIOD);
        if (s->tr_next <= s->t) s->tr_next = s->t + CFG(TR_PERIOD);   /* after a stall: resynchronise */
    }
    while (s->fifo_n > 0 && s->fifo_t[s->fifo_head] + CFG(TR_LATENCY) <= s->t + eps) {
        s->tr_t = s->fifo_t[s->fifo_head];
        s->tr_pose[0] = s->fifo_pose[s->fifo_head][0];
        s->tr_pose[1] = s->fifo_pose[s->fifo_head][1];
        ++s->tr_seq;
        s->fifo_head = (s->fifo_head + 1) % BIRTHSIM_TRACKER_FIFO;
        --s->fifo_n;
    }
}

int birthsim_rig_advance(birthsim_sensors *s, const double *cfg, long n_sub, double h,
                         const double *p_plant, const double *map_plant, double *x, const double *U_cmd,
                         const double *fext, double *U_applied) {
    double mean[4], before[BIRTHSIM_STATE_N];
    const double dt = h * (double)n_sub;
    int status;
    if (n_sub < 1 || !(h > 0.0)) return BIRTHSIM_BAD_ARGS;
    valves(s, cfg, p_plant, U_cmd, dt, mean);
    if (U_applied) memcpy(U_applied, mean, sizeof mean);
    memcpy(before, x, sizeof before);
    status = birthsim_plant_advance(n_sub, h, p_plant, map_plant, x, mean, fext);
    s->t += dt;
    if (status) {
        memcpy(x, before, sizeof before);
        return status;
    }
    tracker(s, cfg, p_plant, x);
    return BIRTHSIM_OK;
}

void birthsim_sensors_read(birthsim_sensors *s, const double *cfg, const double *p_plant, const double *x,
                           double *volts, double *pose, double *age, long *seq) {
    const double P_atm = p_plant[BIRTHSIM_P_P_ATM], lsb = CFG(P_LSB);
    int i;
    for (i = 0; i < 4; ++i) {
        const double u = (x[BIRTHSIM_STATE_G_P + i] - P_atm) / CFG(P_SPAN);
        double v;
        if (s->p_read && u != s->p_u[i]) {                 /* the hysteresis state, exact over the change */
            const double du = u - s->p_u[i], sg = du > 0.0 ? 1.0 : -1.0;
            s->p_z[i] = CFG(P_HYST_W) > 0.0 ? sg + (s->p_z[i] - sg) * exp(-fabs(du) / CFG(P_HYST_W)) : sg;
        }
        s->p_u[i] = u;
        /* the nominal line as before these models, then the static errors (0.0 with their bounds at 0) */
        v = CFG(P_V_ZERO) + CFG(P_V_SPAN) * (x[BIRTHSIM_STATE_G_P + i] - P_atm) / CFG(P_SPAN)
            + CFG(P_V_SPAN) * (u * s->p_gain[i] + s->p_nonlin[i] * (6.0 * u * u - 6.0 * u + 1.0)
                               - s->p_hyst[i] * s->p_z[i] * 4.0 * u * (1.0 - u))
            + s->p_offset[i] + CFG(P_NOISE) * rng_normal(&s->rng);
        v = fmin(fmax(v, CFG(P_SAT_LO)), CFG(P_SAT_HI));
        volts[i] = lsb > 0.0 ? nearbyint(v / lsb) * lsb : v;
    }
    s->p_read = 1;
    pose[0] = s->tr_pose[0];
    pose[1] = s->tr_pose[1];
    *age = s->t - s->tr_t;
    *seq = s->tr_seq;
}

int birthsim_rig_tick(birthsim_sensors *s, const double *cfg, long n_sub, double h,
                      const double *p_plant, const double *map_plant, double *x, const double *U_cmd,
                      const double *fext, double *U_applied, double *volts, double *pose, double *age, long *seq) {
    int status = birthsim_rig_advance(s, cfg, n_sub, h, p_plant, map_plant, x, U_cmd, fext, U_applied);
    birthsim_sensors_read(s, cfg, p_plant, x, volts, pose, age, seq);
    return status;
}

void birthsim_pressure_pa(const birthsim_estimator *e, const double *cfg, double P_atm, const double *volts,
                          double *P) {
    int i;
    for (i = 0; i < 4; ++i) P[i] = P_atm + (volts[i] - e->p_tare[i] - CFG(P_V_ZERO)) * CFG(P_SPAN) / CFG(P_V_SPAN);
}

void birthsim_tare(birthsim_sensors *s, birthsim_estimator *e, const double *cfg, const double *p_plant,
                   const double *x, long n) {
    double sum[4] = {0.0, 0.0, 0.0, 0.0}, volts[4], pose[2], age;
    long k, seq;
    int i;
    if (n < 1) return;
    for (k = 0; k < n; ++k) {
        birthsim_sensors_read(s, cfg, p_plant, x, volts, pose, &age, &seq);
        for (i = 0; i < 4; ++i) sum[i] += volts[i];
    }
    /* the line's output at gauge 0 is v_zero: what is left is the sensor's offset */
    for (i = 0; i < 4; ++i) e->p_tare[i] = sum[i] / (double)n - CFG(P_V_ZERO);
}

/* ---------------------------------------------------------------- the estimator */
void birthsim_estimator_reset(birthsim_estimator *e) {
    memset(e, 0, sizeof *e);
    e->seq = -1;
    e->y_meas[0] = e->y_meas[1] = NAN;
}

static void ab_restart(birthsim_estimator *e, const double *y, double t) {
    int i;
    for (i = 0; i < 2; ++i) { e->y[i] = y[i]; e->v[i] = 0.0; }
    e->t = e->t_sample = t;
    e->init = 1;
}

static void ab_fuse(birthsim_estimator *e, const double *cfg, const double *y, double t_m) {
    double dt, r, alpha, beta;
    int i;
    if (!e->init || t_m - e->t_sample > CFG(EST_DT_MAX)) { ab_restart(e, y, t_m); return; }
    dt = fmax(t_m - e->t_sample, CFG(EST_DT_MIN));
    r = exp(-TWO_PI * CFG(EST_BANDWIDTH) * dt);
    alpha = 1.0 - r * r;
    beta = (1.0 - r) * (1.0 - r);
    for (i = 0; i < 2; ++i) {
        const double pred = e->y[i] + e->v[i] * (t_m - e->t), err = y[i] - pred;
        e->y[i] = pred + alpha * err;
        e->v[i] = fmin(fmax(e->v[i] + (beta / dt) * err, -CFG(EST_V_MAX)), CFG(EST_V_MAX));
    }
    e->t = e->t_sample = t_m;
}

/* ---- Kalman (est_kind 1): an extended Kalman filter on x = (y1, y2, v1, v2, d1, d2) */
#define NX 6

/* 2x2 helpers, column-major as CasADi writes them: m = [m0 m2; m1 m3] */
static int inv2(const double *m, double *out) {
    const double det = m[0] * m[3] - m[2] * m[1];
    if (!isfinite(det) || fabs(det) < 1e-300) return 1;
    out[0] = m[3] / det; out[1] = -m[1] / det; out[2] = -m[2] / det; out[3] = m[0] / det;
    return 0;
}
static void mul2(const double *a, const double *b, double *out) {      /* out = a b */
    double r[4];
    r[0] = a[0] * b[0] + a[2] * b[1]; r[1] = a[1] * b[0] + a[3] * b[1];
    r[2] = a[0] * b[2] + a[2] * b[3]; r[3] = a[1] * b[2] + a[3] * b[3];
    memcpy(out, r, sizeof r);
}

static void kf_push(birthsim_estimator *e, const double *P) {
    int j = (e->h_head + e->h_n) % BIRTHSIM_EST_HISTORY;
    if (e->h_n == BIRTHSIM_EST_HISTORY) {
        e->h_head = (e->h_head + 1) % BIRTHSIM_EST_HISTORY;
        --e->h_n;
    }
    e->h_t[j] = e->t;
    memcpy(e->h_x[j], e->x, sizeof e->x);
    memcpy(e->h_cov[j], e->cov, sizeof e->cov);
    memcpy(e->h_P[j], P, sizeof e->h_P[j]);
    ++e->h_n;
}

static void kf_restart(birthsim_estimator *e, const double *cfg, const double *y, double t, const double *P) {
    int i;
    memset(e->x, 0, sizeof e->x);
    memset(e->cov, 0, sizeof e->cov);
    e->x[0] = y[0]; e->x[1] = y[1];
    for (i = 0; i < 2; ++i) {
        e->cov[i][i] = CFG(EST_SIGMA_POS) * CFG(EST_SIGMA_POS);
        e->cov[2 + i][2 + i] = CFG(EST_INIT_V) * CFG(EST_INIT_V);
        e->cov[4 + i][4 + i] = CFG(EST_INIT_D) * CFG(EST_INIT_D);
    }
    e->t = t;
    e->h_head = e->h_n = 0;
    kf_push(e, P);
    e->init = 1;
}

/* one prediction of x and cov over dt with the pressures P: the plant model's acceleration
 * (generated est_accel) plus d, the velocity stepped linearly implicitly (the friction is stiff) */
static void kf_predict(double *x, double cov[NX][NX], const double *cfg, const casadi_real *p_ctl, const double *P,
                       double dt) {
    double a[2], Av[4], Aq[4], I_dtA[4], Minv[4], G[4], Dv[4], Dq[4], dv[2], F[NX][NX], FP[NX][NX];
    casadi_real y_c[2], v_c[2], P_c[4], v_sgn_c, a_c[2], Av_c[4], Aq_c[4];
    const casadi_real *args[5];
    casadi_real *res[3];
    int i, j, k, rc;
    if (!(dt > 0.0)) return;
    to_c(y_c, x, 2); to_c(v_c, x + 2, 2); to_c(P_c, P, 4); to_c(&v_sgn_c, &CFG(EST_V_SGN), 1);
    args[0] = y_c; args[1] = v_c; args[2] = P_c; args[3] = &v_sgn_c; args[4] = p_ctl;
    res[0] = a_c; res[1] = Av_c; res[2] = Aq_c;
    rc = call(birthsim_est_accel, args, 5, res, 3);
    from_c(a, a_c, 2); from_c(Av, Av_c, 4); from_c(Aq, Aq_c, 4);
    if (rc || !isfinite(a[0]) || !isfinite(a[1])) {
        memset(a, 0, sizeof a); memset(Av, 0, sizeof Av); memset(Aq, 0, sizeof Aq);
    }
    for (i = 0; i < 4; ++i) I_dtA[i] = -dt * Av[i];
    I_dtA[0] += 1.0; I_dtA[3] += 1.0;
    if (inv2(I_dtA, Minv)) { Minv[0] = Minv[3] = 1.0; Minv[1] = Minv[2] = 0.0; }
    for (i = 0; i < 4; ++i) G[i] = dt * Minv[i];                  /* d dv / d d */
    mul2(G, Av, Dv);                                                /* d dv / d v */
    mul2(G, Aq, Dq);                                                /* d dv / d y */
    dv[0] = G[0] * (a[0] + x[4]) + G[2] * (a[1] + x[5]);
    dv[1] = G[1] * (a[0] + x[4]) + G[3] * (a[1] + x[5]);
    /* the Jacobian of the step, blocks (y, v, d) */
    memset(F, 0, sizeof F);
    for (i = 0; i < 2; ++i)
        for (j = 0; j < 2; ++j) {
            const int c = i + 2 * j;                                  /* column-major 2x2 entry (i, j) */
            const double id = i == j ? 1.0 : 0.0;
            F[i][j] = id + 0.5 * dt * Dq[c];
            F[i][2 + j] = dt * (id + 0.5 * Dv[c]);
            F[i][4 + j] = 0.5 * dt * G[c];
            F[2 + i][j] = Dq[c];
            F[2 + i][2 + j] = id + Dv[c];
            F[2 + i][4 + j] = G[c];
            F[4 + i][4 + j] = id;
        }
    for (i = 0; i < 2; ++i) {
        x[i] += dt * (x[2 + i] + 0.5 * dv[i]);
        x[2 + i] = fmin(fmax(x[2 + i] + dv[i], -CFG(EST_V_MAX)), CFG(EST_V_MAX));
    }
    for (i = 0; i < NX; ++i)
        for (j = 0; j < NX; ++j) {
            double sum = 0.0;
            for (k = 0; k < NX; ++k) sum += F[i][k] * cov[k][j];
            FP[i][j] = sum;
        }
    for (i = 0; i < NX; ++i)
        for (j = 0; j < NX; ++j) {
            double sum = 0.0;
            for (k = 0; k < NX; ++k) sum += FP[i][k] * F[j][k];
            cov[i][j] = sum;
        }
    for (i = 0; i < 2; ++i) {
        cov[2 + i][2 + i] += CFG(EST_Q_ACC) * CFG(EST_Q_ACC) * dt;
        cov[4 + i][4 + i] += CFG(EST_Q_DIST) * CFG(EST_Q_DIST) * dt;
    }
}

/* the measurement update with the pistons y of a sample: R = sigma_pos^2 (J^T J)^-1 (the
 * tracker's Cartesian noise seen through the IKM, J = d pos / d q at the estimate) */
static void kf_update(double *x, double cov[NX][NX], const double *cfg, const casadi_real *p_ctl, const double *y) {
    double J[4], JtJ[4], R[4], S[4], Sinv[4], K[NX][2], e[2], PH[NX][2], KHP[NX][NX];
    const double s2 = CFG(EST_SIGMA_POS) * CFG(EST_SIGMA_POS);
    int i, j;
    if (eval2(birthsim_jacobian, x, p_ctl, J, 4) || !isfinite(J[0] + J[1] + J[2] + J[3])) {
        J[0] = J[3] = 1.0; J[1] = J[2] = 0.0;
    }
    JtJ[0] = J[0] * J[0] + J[1] * J[1]; JtJ[3] = J[2] * J[2] + J[3] * J[3];
    JtJ[1] = JtJ[2] = J[0] * J[2] + J[1] * J[3];
    if (inv2(JtJ, R)) { R[0] = R[3] = 1.0; R[1] = R[2] = 0.0; }
    for (i = 0; i < 4; ++i) R[i] *= s2;
    for (i = 0; i < NX; ++i) { PH[i][0] = cov[i][0]; PH[i][1] = cov[i][1]; }
    S[0] = cov[0][0] + R[0]; S[1] = cov[1][0] + R[1]; S[2] = cov[0][1] + R[2]; S[3] = cov[1][1] + R[3];
    if (inv2(S, Sinv)) return;
    for (i = 0; i < NX; ++i) {
        K[i][0] = PH[i][0] * Sinv[0] + PH[i][1] * Sinv[1];
        K[i][1] = PH[i][0] * Sinv[2] + PH[i][1] * Sinv[3];
    }
    e[0] = y[0] - x[0];
    e[1] = y[1] - x[1];
    for (i = 0; i < NX; ++i) x[i] += K[i][0] * e[0] + K[i][1] * e[1];
    for (i = 0; i < 2; ++i) x[2 + i] = fmin(fmax(x[2 + i], -CFG(EST_V_MAX)), CFG(EST_V_MAX));
    for (i = 0; i < NX; ++i)
        for (j = 0; j < NX; ++j) KHP[i][j] = K[i][0] * cov[0][j] + K[i][1] * cov[1][j];
    for (i = 0; i < NX; ++i)
        for (j = 0; j < NX; ++j) cov[i][j] -= KHP[i][j];
    for (i = 0; i < NX; ++i)                                        /* keep it symmetric */
        for (j = i + 1; j < NX; ++j) cov[i][j] = cov[j][i] = 0.5 * (cov[i][j] + cov[j][i]);
}

/* predict from e->t to t with the pressures P measured now */
static void kf_advance(birthsim_estimator *e, const double *cfg, const casadi_real *p_ctl, const double *P, double t) {
    if (!(t > e->t)) return;
    kf_predict(e->x, e->cov, cfg, p_ctl, P, t - e->t);
    e->t = t;
    kf_push(e, P);
}

/* fuse a sample y taken at t_m: update the estimate kept for t_m, then replay the predictions
 * since with the pressures they used (the tracker's latency is not a delay in the estimate) */
static void kf_fuse(birthsim_estimator *e, const double *cfg, const casadi_real *p_ctl, const double *y, double t_m,
                    const double *P) {
    double x[NX], cov[NX][NX];
    int k, j, best = -1;
    if (t_m - e->t_sample > CFG(EST_DT_MAX)) { kf_restart(e, cfg, y, e->t, P); e->t_sample = t_m; return; }
    for (k = 0; k < e->h_n; ++k) {
        j = (e->h_head + k) % BIRTHSIM_EST_HISTORY;
        if (e->h_t[j] <= t_m + 1e-12) best = k;
        else break;
    }
    if (best < 0) best = 0;                    /* older than the history: fused at its oldest entry */
    j = (e->h_head + best) % BIRTHSIM_EST_HISTORY;
    memcpy(x, e->h_x[j], sizeof x);
    memcpy(cov, e->h_cov[j], sizeof cov);
    kf_update(x, cov, cfg, p_ctl, y);
    memcpy(e->h_x[j], x, sizeof x);
    memcpy(e->h_cov[j], cov, sizeof cov);
    for (k = best + 1; k < e->h_n; ++k) {
        const int jp = (e->h_head + k - 1) % BIRTHSIM_EST_HISTORY;
        j = (e->h_head + k) % BIRTHSIM_EST_HISTORY;
        kf_predict(x, cov, cfg, p_ctl, e->h_P[j], e->h_t[j] - e->h_t[jp]);
        memcpy(e->h_x[j], x, sizeof x);
        memcpy(e->h_cov[j], cov, sizeof cov);
    }
    memcpy(e->x, x, sizeof x);
    memcpy(e->cov, cov, sizeof cov);
    e->t_sample = t_m;
}

int birthsim_estimate(birthsim_estimator *e, const double *cfg, const casadi_real *p_ctl,
                      const double *pose, double t_meas, long seq, double t, const double *P,
                      double *meas, double *q_sample) {
    const int kalman = CFG(EST_KIND) == 1.0;
    int i;
    if (kalman && e->init) kf_advance(e, cfg, p_ctl, P, t);
    if (pose && seq != e->seq) {
        double q[2];
        e->seq = seq;
        if (eval2(birthsim_ikm, pose, p_ctl, q, 2) || !isfinite(q[0]) || !isfinite(q[1])) {
            q[0] = q[1] = NAN;
        } else if (kalman) {
            if (!e->init) { kf_restart(e, cfg, q, t, P); e->t_sample = t_meas; }
            else kf_fuse(e, cfg, p_ctl, q, t_meas, P);
        } else {
            ab_fuse(e, cfg, q, t_meas);
        }
        e->y_meas[0] = q[0];
        e->y_meas[1] = q[1];
    }
    if (q_sample) { q_sample[0] = e->y_meas[0]; q_sample[1] = e->y_meas[1]; }
    if (!e->init) {
        for (i = 0; i < BIRTHSIM_MEAS_N; ++i) meas[i] = NAN;
        return 0;
    }
    if (kalman) {                                   /* predicted to t above */
        meas[BIRTHSIM_MEAS_Y1] = e->x[0];
        meas[BIRTHSIM_MEAS_Y2] = e->x[1];
        meas[BIRTHSIM_MEAS_V1] = e->x[2];
        meas[BIRTHSIM_MEAS_V2] = e->x[3];
    } else {                                        /* extrapolated from the state's time */
        meas[BIRTHSIM_MEAS_Y1] = e->y[0] + e->v[0] * (t - e->t);
        meas[BIRTHSIM_MEAS_Y2] = e->y[1] + e->v[1] * (t - e->t);
        meas[BIRTHSIM_MEAS_V1] = e->v[0];
        meas[BIRTHSIM_MEAS_V2] = e->v[1];
    }
    for (i = 0; i < BIRTHSIM_MEAS_G_P_N; ++i) meas[BIRTHSIM_MEAS_G_P + i] = P[i];
    for (i = 0; i < BIRTHSIM_MEAS_N; ++i)
        if (!isfinite(meas[i])) return 0;
    return 1;
}
