/*
 * birthsim tick: one period of the hardware control loop.  See birthsim_tick.h.
 *
 * The order inside a tick, and every rule, are those documented in
 * src/birthsim/rt/control_loop.py (the shell), rt/safety.py (faults, states) and rt/moves.py
 * (reference moves); this file is their one implementation.
 *
 * Reference moves (rt/moves.py): the C^3 septic smoothstep
 *     s(u) = 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7,  u = (t - t0) / T in [0, 1]
 * (zero velocity, acceleration and jerk at both ends, eq. 22 needs y_d in C^3) from the
 * current values to the new ones, for the Cartesian position and both K_pneud alike; the
 * Cartesian jet goes to the joints through the generated joint_reference (eqs. 4, 22).
 *
 * Checks of a path (src/birthsim/workspace.py check_cartesian, feasibility.py check), at
 * tick_cfg.path_points points: the IKM (eq. 4) exists, the workspace margins (strokes,
 * arcsin domains of eq. 2) are >= 0, and the schedule is one the controller's tuning
 * realises there: eq. (64) through gain_tuning (K_clxy = 0, eq. 67 takes a diagonal
 * K_cart), or the controller's own margins (cartesian_tuning).
 *
 * No allocation, no global mutable state, no I/O; C99.  The tick's own numbers are double;
 * what goes into or comes out of a generated function is casadi_real (float in a float32
 * build: the parameters and the valve map of birthsim_tick_cfg too), converted at the call.
 */
#include <math.h>
#include <string.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_controllers.h"
#include "birthsim_sim.h"
#include "birthsim_sense.h"
#include "birthsim_tick.h"

#define N_KINDS 13
#define CFG(name) cfg->loop[BIRTHSIM_TICK_CFG_##name]
#define IN(name) in[BIRTHSIM_TICK_IN_##name]
#define OUT(name) out[BIRTHSIM_TICK_OUT_##name]
#define BIT(kind) (1u << BIRTHSIM_FAULT_##kind)
/* Round-off allowance of the supervisor's time comparisons (a healthy time of exactly
 * arm_after, summed from k T, must count as reached). */
#define TIME_EPS 1e-12

/* work sizes of every generated function the tick calls (birthsim_call.h) */
#define FN_SZ(k) MAX2(MAX2(MAX2(birthsim_fkm_SZ_##k, birthsim_ikm_SZ_##k), \
                           MAX2(birthsim_workspace_margins_SZ_##k, birthsim_joint_reference_SZ_##k)), \
                      MAX2(MAX2(birthsim_gain_tuning_SZ_##k, birthsim_cartesian_tuning_SZ_##k), \
                           MAX2(MAX2(birthsim_f_pneu_SZ_##k, birthsim_k_pneu_SZ_##k), \
                                MAX2(birthsim_k_pneu_full_SZ_##k, BIRTHSIM_CONTROLLERS_SZ_##k))))
#include "birthsim_call.h"

#if BIRTHSIM_FAULT_OPERATOR + 1 != N_KINDS
#error "FAULT_KINDS of models/layout.py changed: update N_KINDS"
#endif

struct birthsim_tick_state_s {
    birthsim_estimator est;
    int state;
    unsigned active, prev, latched;
    int has_healthy;
    double healthy_since;                  /* s */
    double healthy_n;                      /* sensor datagrams received in a row with no fault active */
    int new_sample;                        /* a datagram arrived this tick */
    int has_start;
    double t_start;                        /* s: loop clock at the first tick (the no-data timeout) */
    int last_cause;                        /* kind of the last fault that rose (-1: none) */
    double det[N_KINDS][4];                /* this tick's first cause of each kind (tick_out f_* fields) */
    int have_last;                         /* a valid sample arrived once */
    double last_t_rx, last_tracker_age;    /* s */
    unsigned sample_bits;                  /* faults of the newest sample, asserted until the next one */
    double sample_det[N_KINDS][4];
    double pkt_until;                      /* s: the packet fault is held until then */
    double P[4];                           /* Pa abs, tared, as the estimator uses them */
    int tared;
    long tare_n;
    double tare_sum[4];                    /* V */
    double p_offset[4];                    /* Pa */
    int has_tr_seq;
    double tr_seq;                         /* counter of the last tracker sample handed on */
    double y_meas[2], F_pneu[2], K_pneu[2];
    double meas[BIRTHSIM_MEAS_N];
    /* the reference: a move from (pos0, K0) to (pos1, K1) over [t0, t0 + T] */
    double pos0[2], pos1[2], K0[2], K1[2], t0, T;
    int ref_valid;                         /* ref and ref_pos hold the last reference computed */
    double ref[BIRTHSIM_REF_N], ref_pos[2];
    double sched[BIRTHSIM_SCHED_N];
    double xi[BIRTHSIM_XI_N];
    int has_k_prev;
    double k_prev;                         /* index of the last tick that ran the integrators */
    casadi_real ref_c[BIRTHSIM_REF_N];     /* ref, as the controller takes it */
    double *ev;                            /* this call's event records (or NULL) */
    int n_ev;
    int stop[2];                           /* end-stop contact by the estimate: +1 top, -1 bottom, 0 none */
};

long birthsim_tick_state_size(void) { return (long)sizeof(birthsim_tick_state); }

/* ---------------------------------------------------------------- generated functions */
static int all_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static void fill(double *x, int n, double v) {
    int i;
    for (i = 0; i < n; ++i) x[i] = v;
}

/* ---------------------------------------------------------------- events and faults */
static void event(birthsim_tick_state *st, int type, double a, double b, double why, double value) {
    double *e;
    if (!st->ev || st->n_ev >= BIRTHSIM_TICK_EVENTS_MAX) return;
    e = st->ev + (long)st->n_ev * BIRTHSIM_TICK_EVENT_N;
    e[BIRTHSIM_TICK_EVENT_TYPE] = type;
    e[BIRTHSIM_TICK_EVENT_A] = a;
    e[BIRTHSIM_TICK_EVENT_B] = b;
    e[BIRTHSIM_TICK_EVENT_WHY] = why;
    e[BIRTHSIM_TICK_EVENT_VALUE] = value;
    ++st->n_ev;
}

static void begin(birthsim_tick_state *st) {
    st->prev = st->active;
    st->active = 0;
    fill(&st->det[0][0], N_KINDS * 4, NAN);
}

/* a fault of this tick; the first cause of a kind is kept (rt/safety.py Supervisor.fault) */
static void fault(birthsim_tick_state *st, int kind, double variant, double index, double value, double bound) {
    const unsigned bit = 1u << kind;
    if (!(st->active & bit)) {
        st->det[kind][0] = variant;
        st->det[kind][1] = index;
        st->det[kind][2] = value;
        st->det[kind][3] = bound;
    }
    st->active |= bit;
}

static void set_state(birthsim_tick_state *st, int new_state, int why, double value) {
    if (new_state != st->state) {
        event(st, BIRTHSIM_TICK_EV_STATE, st->state, new_state, why, value);
        st->state = new_state;
        if (new_state == BIRTHSIM_LOOP_WAIT) {
            st->has_healthy = 0;
            st->healthy_n = 0.0;
        }
    }
}

/* this tick's faults applied to the state machine.  Arming (WAIT -> RUN) and an auto-recover
 * (SAFE -> RUN) need both: the data healthy for arm_after (auto_recover) s, and at least
 * arm_samples sensor datagrams received in a row with no fault active, the last one this
 * tick or before.  Without data the loop never arms (and watch() raises the timeout). */
static int end_tick(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, double t, int arming) {
    const unsigned rising = st->active & ~st->prev;
    double healthy_for;
    int kind;
    for (kind = 0; kind < N_KINDS; ++kind)
        if (rising & (1u << kind)) {
            st->last_cause = kind;
            event(st, BIRTHSIM_TICK_EV_FAULT, kind, st->state, arming, 0.0);
        }
    if (st->active) {
        st->has_healthy = 0;
        st->healthy_n = 0.0;
        if ((st->active & BIT(OPERATOR)) && st->state != BIRTHSIM_LOOP_STOP) {  /* latches from any state */
            st->latched |= BIT(OPERATOR);
            set_state(st, BIRTHSIM_LOOP_SAFE, BIRTHSIM_TICK_WHY_FAULT, st->last_cause);
        }
        if (st->state == BIRTHSIM_LOOP_RUN || st->state == BIRTHSIM_LOOP_SAFE) {   /* in WAIT: arming waits */
            st->latched |= st->active;
            if (st->state == BIRTHSIM_LOOP_RUN)
                set_state(st, BIRTHSIM_LOOP_SAFE, BIRTHSIM_TICK_WHY_FAULT, st->last_cause);
        }
        return st->state;
    }
    if (!st->has_healthy) {
        st->has_healthy = 1;
        st->healthy_since = t;
    }
    if (st->new_sample) st->healthy_n += 1.0;
    healthy_for = t - st->healthy_since;
    if (st->healthy_n < CFG(ARM_SAMPLES)) return st->state;
    if (st->state == BIRTHSIM_LOOP_WAIT && healthy_for >= CFG(ARM_AFTER) - TIME_EPS && !st->latched) {
        set_state(st, BIRTHSIM_LOOP_RUN, BIRTHSIM_TICK_WHY_DATA_HEALTHY, st->healthy_n);
    } else if (st->state == BIRTHSIM_LOOP_SAFE && CFG(AUTO_RECOVER) > 0.0
               && healthy_for >= CFG(AUTO_RECOVER) - TIME_EPS && !(st->latched & BIT(OPERATOR))) {
        st->latched = 0;
        set_state(st, BIRTHSIM_LOOP_RUN, BIRTHSIM_TICK_WHY_AUTO_RECOVER, healthy_for);
    }
    return st->state;
}

/* ---------------------------------------------------------------- reference moves */
/* s, ds/du, d2s/du2, d3s/du3 of the septic smoothstep, clamped to [0, 1] */
static void septic(double u, double *s) {
    double u2, u3;
    if (u <= 0.0) { s[0] = s[1] = s[2] = s[3] = 0.0; return; }
    if (u >= 1.0) { s[0] = 1.0; s[1] = s[2] = s[3] = 0.0; return; }
    u2 = u * u;
    u3 = u * u * u;
    s[0] = u2 * u2 * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u3);
    s[1] = u3 * (140.0 - 420.0 * u + 420.0 * u2 - 140.0 * u3);
    s[2] = u2 * (420.0 - 1680.0 * u + 2100.0 * u2 - 840.0 * u3);
    s[3] = u * (840.0 - 5040.0 * u + 8400.0 * u2 - 4200.0 * u3);
}

static int moving(const birthsim_tick_state *st, double t) { return st->T > 0.0 && t < st->t0 + st->T; }

/* the Cartesian jet (column-major 2 x 4: position, velocity, acceleration, jerk), K_pneud and its rate at t */
static void ref_at(const birthsim_tick_state *st, double t, double *jet, double *K, double *dK) {
    int i;
    fill(jet, 8, 0.0);
    if (st->T > 0.0) {
        double s[4];
        septic((t - st->t0) / st->T, s);
        for (i = 0; i < 2; ++i) {
            const double dpos = st->pos1[i] - st->pos0[i], dk = st->K1[i] - st->K0[i];
            jet[i] = st->pos0[i] + dpos * s[0];
            jet[2 + i] = dpos * s[1] / st->T;
            jet[4 + i] = dpos * s[2] / pow(st->T, 2.0);
            jet[6 + i] = dpos * s[3] / pow(st->T, 3.0);
            K[i] = st->K0[i] + dk * s[0];
            dK[i] = dk * s[1] / st->T;
        }
        return;
    }
    for (i = 0; i < 2; ++i) {
        jet[i] = st->pos1[i];
        K[i] = st->K1[i];
        dK[i] = 0.0;
    }
}

static void start_move(birthsim_tick_state *st, const double *pos_from, const double *K_from, const double *pos_to,
                       const double *K_to, double t0, double T) {
    int i;
    for (i = 0; i < 2; ++i) {
        st->pos0[i] = pos_from[i];
        st->pos1[i] = pos_to[i];
        st->K0[i] = K_from[i];
        st->K1[i] = K_to[i];
    }
    st->t0 = t0;
    st->T = T;
    st->ref_valid = 0;
}

/* the joint reference (layout ref) at t; 0 on success */
static int reference(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, double t) {
    double jet[8], K[2], dK[2];
    casadi_real jet_c[8], q_d[2], v_d[2], a_d[2], j_d[2];
    const casadi_real *args[2];
    casadi_real *res[4];
    int i;
    ref_at(st, t, jet, K, dK);
    to_c(jet_c, jet, 8);
    args[0] = jet_c; args[1] = cfg->p;
    res[0] = q_d; res[1] = v_d; res[2] = a_d; res[3] = j_d;
    if (call(birthsim_joint_reference, args, 2, res, 4)) return 1;
    for (i = 0; i < 2; ++i) {
        const int c = i ? BIRTHSIM_REF_G_CYL2 : BIRTHSIM_REF_G_CYL1;
        const int kp = i ? BIRTHSIM_REF_G_KPNEU2 : BIRTHSIM_REF_G_KPNEU1;
        st->ref[c] = (double)q_d[i];
        st->ref[c + 1] = (double)v_d[i];
        st->ref[c + 2] = (double)a_d[i];
        st->ref[c + 3] = (double)j_d[i];
        st->ref[kp] = K[i];
        st->ref[kp + 1] = dK[i];
        st->ref_pos[i] = jet[i];
    }
    to_c(st->ref_c, st->ref, BIRTHSIM_REF_N);
    st->ref_valid = 1;
    return 0;
}

/* ---------------------------------------------------------------- checks of a path */
static void chk_clear(double *chk) {
    fill(chk, BIRTHSIM_TICK_CHECK_N, NAN);
    chk[BIRTHSIM_TICK_CHECK_CODE] = BIRTHSIM_TICK_CHECK_OK;
}

static int chk_fail(double *chk, int code, const double *pos, const double *q) {
    chk[BIRTHSIM_TICK_CHECK_CODE] = code;
    chk[BIRTHSIM_TICK_CHECK_X] = pos[0];
    chk[BIRTHSIM_TICK_CHECK_Y] = pos[1];
    if (q) {
        chk[BIRTHSIM_TICK_CHECK_Q1] = q[0];
        chk[BIRTHSIM_TICK_CHECK_Q2] = q[1];
    }
    return code;
}

/* one point: workspace.check_cartesian, then feasibility.check of sched; 0 or a TICK_CHECK code in chk */
static int check_point(const birthsim_tick_cfg *cfg, const double *pos, const double *sched, double *chk) {
    static const int tuning[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_TUNING;
    static const int full_stiffness[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_FULL_STIFFNESS;
    const int c = (int)CFG(CONTROLLER);
    casadi_real pos_c[2], q_c[2], m_c[BIRTHSIM_WORKSPACE_MARGINS_N], K_cart[2], B_cl[2], K_xy, tm_c[5];
    casadi_real K_cl1_c = NAN, K_cl2_c = NAN;
    double q[2], m[BIRTHSIM_WORKSPACE_MARGINS_N], K_cl1 = NAN, K_cl2 = NAN, tm[5];
    const casadi_real *args[5];
    casadi_real *res[7];
    int i, n_m;
    chk_clear(chk);
    if (!all_finite(pos, 2)) return chk_fail(chk, BIRTHSIM_TICK_CHECK_POS_NOT_FINITE, pos, NULL);
    to_c(pos_c, pos, 2);
    args[0] = pos_c; args[1] = cfg->p; res[0] = q_c;
    if (call(birthsim_ikm, args, 2, res, 1)) q_c[0] = q_c[1] = NAN;
    from_c(q, q_c, 2);
    if (!all_finite(q, 2)) return chk_fail(chk, BIRTHSIM_TICK_CHECK_NO_IKM, pos, q);
    args[0] = q_c; args[1] = cfg->p; res[0] = m_c;
    if (call(birthsim_workspace_margins, args, 2, res, 1)) fill(m, BIRTHSIM_WORKSPACE_MARGINS_N, -INFINITY);
    else from_c(m, m_c, BIRTHSIM_WORKSPACE_MARGINS_N);
    for (i = 0; i < BIRTHSIM_WORKSPACE_MARGINS_N; ++i)
        if (m[i] < 0.0) {
            chk[BIRTHSIM_TICK_CHECK_INDEX] = i;
            chk[BIRTHSIM_TICK_CHECK_VALUE] = -m[i];
            return chk_fail(chk, BIRTHSIM_TICK_CHECK_WORKSPACE, pos, q);
        }
    if (!all_finite(sched, BIRTHSIM_SCHED_N)) return chk_fail(chk, BIRTHSIM_TICK_CHECK_SCHED_NOT_FINITE, pos, q);
    K_xy = (casadi_real)sched[BIRTHSIM_SCHED_K_CLXY];
    if (!full_stiffness[c] && sched[BIRTHSIM_SCHED_K_CLXY] != 0.0) {
        chk[BIRTHSIM_TICK_CHECK_VALUE] = sched[BIRTHSIM_SCHED_K_CLXY];
        return chk_fail(chk, BIRTHSIM_TICK_CHECK_K_CLXY, pos, q);
    }
    K_cart[0] = (casadi_real)sched[BIRTHSIM_SCHED_K_CLX]; K_cart[1] = (casadi_real)sched[BIRTHSIM_SCHED_K_CLY];
    B_cl[0] = (casadi_real)sched[BIRTHSIM_SCHED_B_CL1]; B_cl[1] = (casadi_real)sched[BIRTHSIM_SCHED_B_CL2];
    if (tuning[c] == BIRTHSIM_TUNING_GAIN_TUNING) {
        static const int named[4] = {BIRTHSIM_SCHED_K_CLX, BIRTHSIM_SCHED_K_CLY, BIRTHSIM_SCHED_B_CL1,
                                     BIRTHSIM_SCHED_B_CL2};
        casadi_real gains[4];
        for (i = 0; i < 4; ++i)
            if (!isfinite(sched[named[i]]) || sched[named[i]] < 0.0) {
                chk[BIRTHSIM_TICK_CHECK_INDEX] = named[i];
                chk[BIRTHSIM_TICK_CHECK_VALUE] = sched[named[i]];
                return chk_fail(chk, BIRTHSIM_TICK_CHECK_NEGATIVE, pos, q);
            }
        args[0] = q_c; args[1] = K_cart; args[2] = B_cl; args[3] = cfg->p;
        for (i = 0; i < 4; ++i) res[i] = &gains[i];
        res[4] = &K_cl1_c; res[5] = &K_cl2_c; res[6] = tm_c;
        n_m = BIRTHSIM_TUNING_MARGINS_N;
        if (call(birthsim_gain_tuning, args, 4, res, 7)) fill(tm, n_m, NAN);
        else from_c(tm, tm_c, n_m);
    } else {
        args[0] = q_c; args[1] = K_cart; args[2] = B_cl; args[3] = &K_xy; args[4] = cfg->p;
        res[0] = &K_cl1_c; res[1] = &K_cl2_c; res[2] = tm_c;
        n_m = BIRTHSIM_FULL_TUNING_MARGINS_N;
        if (call(birthsim_cartesian_tuning, args, 5, res, 3)) fill(tm, n_m, NAN);
        else from_c(tm, tm_c, n_m);
    }
    K_cl1 = (double)K_cl1_c;
    K_cl2 = (double)K_cl2_c;
    for (i = 0; i < n_m; ++i)
        if (!(tm[i] >= 0.0)) {
            int j;
            for (j = 0; j < n_m; ++j) chk[BIRTHSIM_TICK_CHECK_G_MARGINS + j] = tm[j];
            chk[BIRTHSIM_TICK_CHECK_K_CL1] = K_cl1;
            chk[BIRTHSIM_TICK_CHECK_K_CL2] = K_cl2;
            return chk_fail(chk, tuning[c] == BIRTHSIM_TUNING_GAIN_TUNING ? BIRTHSIM_TICK_CHECK_EQ64
                                                                          : BIRTHSIM_TICK_CHECK_MARGINS, pos, q);
        }
    return BIRTHSIM_TICK_CHECK_OK;
}

/* the n points u_i = u0 + i (1 - u0) / (n - 1), the last exactly 1 (as numpy's linspace) */
static double lin(double u0, int i, int n) {
    return i == n - 1 ? 1.0 : (double)i * ((1.0 - u0) / (double)(n - 1)) + u0;
}

/* the rest of the current move (or its target) against sched; 0 or a code */
static int check_rest(const birthsim_tick_cfg *cfg, const birthsim_tick_state *st, double t, const double *sched,
                      double *chk) {
    const int n = (int)CFG(PATH_POINTS);
    int i, j;
    if (!moving(st, t)) return check_point(cfg, st->pos1, sched, chk);
    for (i = 0; i < n; ++i) {
        double s[4], pt[2];
        septic(lin((t - st->t0) / st->T, i, n), s);
        for (j = 0; j < 2; ++j) pt[j] = st->pos0[j] + (st->pos1[j] - st->pos0[j]) * s[0];
        if (check_point(cfg, pt, sched, chk)) return (int)chk[BIRTHSIM_TICK_CHECK_CODE];
    }
    return 0;
}

/* a straight move from start to end: checked at path_points points; its duration (>= dur, ref_min_time, and
 * long enough at ref_speed) in *dur_out; 0 or a code */
static int straight_move(const birthsim_tick_cfg *cfg, const birthsim_tick_state *st, const double *start,
                         const double *end, double dur, double *dur_out, double *chk) {
    const int n = (int)CFG(PATH_POINTS);
    const double d0 = end[0] - start[0], d1 = end[1] - start[1];
    const double dist = sqrt(fma(d1, d1, d0 * d0));       /* the distance, rounded once */
    double d = dur;
    int i, j;
    if (CFG(REF_MIN_TIME) > d) d = CFG(REF_MIN_TIME);
    if (dist / CFG(REF_SPEED) > d) d = dist / CFG(REF_SPEED);
    *dur_out = d;
    for (i = 0; i < n; ++i) {
        const double s = lin(0.0, i, n);
        double pt[2];
        for (j = 0; j < 2; ++j) pt[j] = start[j] + (end[j] - start[j]) * s;
        if (check_point(cfg, pt, st->sched, chk)) return (int)chk[BIRTHSIM_TICK_CHECK_CODE];
    }
    return 0;
}

/* ---------------------------------------------------------------- start */
int birthsim_tick_init(const birthsim_tick_cfg *cfg, birthsim_tick_state *st) {
    int i;
    if (!cfg || !st || !cfg->loop || !cfg->sense || !cfg->p || !cfg->valve_map) return BIRTHSIM_BAD_ARGS;
    if (!(CFG(CONTROLLER) >= 0.0 && CFG(CONTROLLER) < BIRTHSIM_N_CONTROLLERS) || !(CFG(PERIOD) > 0.0)
        || !(CFG(PATH_POINTS) >= 2.0 && CFG(PATH_POINTS) <= BIRTHSIM_TICK_PATH_MAX) || !(CFG(REF_SPEED) > 0.0))
        return BIRTHSIM_BAD_ARGS;
    memset(st, 0, sizeof *st);
    birthsim_estimator_reset(&st->est);
    st->state = BIRTHSIM_LOOP_WAIT;
    st->last_cause = -1;
    st->pkt_until = -INFINITY;
    fill(st->P, 4, NAN);
    st->tared = CFG(TARE_SAMPLES) == 0.0;
    fill(st->y_meas, 2, NAN);
    fill(st->F_pneu, 2, NAN);
    fill(st->K_pneu, 2, NAN);
    fill(st->meas, BIRTHSIM_MEAS_N, NAN);
    fill(&st->det[0][0], N_KINDS * 4, NAN);
    st->pos0[0] = st->pos1[0] = CFG(X_CD);
    st->pos0[1] = st->pos1[1] = CFG(Y_CD);
    st->K0[0] = st->K1[0] = CFG(K_PNEUD1);
    st->K0[1] = st->K1[1] = CFG(K_PNEUD2);
    for (i = 0; i < BIRTHSIM_SCHED_N; ++i) st->sched[i] = cfg->loop[BIRTHSIM_TICK_CFG_G_SCHED + i];
    return BIRTHSIM_OK;
}

int birthsim_tick_stop(birthsim_tick_state *st) {
    const int before = st->state;
    st->state = BIRTHSIM_LOOP_STOP;
    return before;
}

/* ---------------------------------------------------------------- the tick's parts */
static void packet_faults(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *in, double *out) {
    const double now = IN(NOW);
    OUT(PKT_NEW_CAUSE) = 0.0;
    if (IN(N_PKT_ERR) > 0.0) {
        OUT(PKT_NEW_CAUSE) = now >= st->pkt_until;
        st->pkt_until = now + CFG(PACKET_FAULT_HOLD);
    }
    if (now < st->pkt_until) fault(st, BIRTHSIM_FAULT_PACKET, 0.0, NAN, NAN, NAN);  /* a burst is one episode */
}

static void sample_fault(birthsim_tick_state *st, int kind, double variant, double index, double value,
                         double bound) {
    st->sample_bits |= 1u << kind;
    st->sample_det[kind][0] = variant;
    st->sample_det[kind][1] = index;
    st->sample_det[kind][2] = value;
    st->sample_det[kind][3] = bound;
}

/* the faults of a new sample (kept until the next one arrives); 1 if its values are finite */
static int judge(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *in, const double *P_raw) {
    const double *v = in + BIRTHSIM_TICK_IN_G_VOLTS;
    const unsigned long flags = (unsigned long)IN(RIG_FLAGS), mask = (unsigned long)CFG(RIG_FAULT_MASK);
    int i;
    st->sample_bits = 0;
    fill(&st->sample_det[0][0], N_KINDS * 4, NAN);
    if (!all_finite(v, 4) || !all_finite(in + BIRTHSIM_TICK_IN_G_POSE, 2) || !isfinite(IN(TRACKER_AGE))) {
        sample_fault(st, BIRTHSIM_FAULT_NAN, 0.0, NAN, NAN, NAN);
        return 0;
    }
    for (i = 0; i < 4; ++i)
        if (v[i] < CFG(V_VALID_LO) || v[i] > CFG(V_VALID_HI)) {
            sample_fault(st, BIRTHSIM_FAULT_SENSOR_RANGE, 0.0, i, v[i], v[i] < CFG(V_VALID_LO) ? CFG(V_VALID_LO)
                                                                                               : CFG(V_VALID_HI));
            break;
        }
    for (i = 0; i < 4; ++i)
        if (P_raw[i] < CFG(P_MIN) || P_raw[i] > CFG(P_MAX)) {
            sample_fault(st, BIRTHSIM_FAULT_PRESSURE, 0.0, i, P_raw[i],
                         P_raw[i] < CFG(P_MIN) ? CFG(P_MIN) : CFG(P_MAX));
            break;
        }
    if (isfinite(IN(AGE_BOUND)) && IN(AGE_BOUND) > CFG(PACKET_AGE_MAX))
        sample_fault(st, BIRTHSIM_FAULT_DELAYED, 0.0, NAN, IN(AGE_BOUND), CFG(PACKET_AGE_MAX));
    if (flags & mask) sample_fault(st, BIRTHSIM_FAULT_RIG, 0.0, NAN, (double)(flags & mask), NAN);
    return 1;
}

/* judge a new sample; its pressures (tared) and its tracker pose (if new) for the estimator; 1 if a pose is */
static int take_sample(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *in, double *pose,
                       double *t_meas, long *seq) {
    const double P_atm = (double)cfg->p[BIRTHSIM_P_P_ATM];
    double P_raw[4];
    int i;
    st->new_sample = IN(NEW_SAMPLE) != 0.0;
    if (!st->new_sample) return 0;
    st->have_last = 1;
    st->last_t_rx = IN(T_RX);
    st->last_tracker_age = IN(TRACKER_AGE);
    for (i = 0; i < 4; ++i)          /* the pressure line, inverted: P = P_atm + (V - v_zero) span / v_span */
        P_raw[i] = P_atm + (in[BIRTHSIM_TICK_IN_G_VOLTS + i] - CFG(P_V_ZERO)) * CFG(P_SPAN) / CFG(P_V_SPAN);
    if (!judge(cfg, st, in, P_raw)) return 0;
    if (!st->tared && (double)st->tare_n < CFG(TARE_SAMPLES)) {
        for (i = 0; i < 4; ++i) st->tare_sum[i] += in[BIRTHSIM_TICK_IN_G_VOLTS + i];
        ++st->tare_n;
    }
    for (i = 0; i < 4; ++i) st->P[i] = P_raw[i] - st->p_offset[i];
    if (st->has_tr_seq && IN(TRACKER_SEQ) == st->tr_seq) return 0;
    st->has_tr_seq = 1;
    st->tr_seq = IN(TRACKER_SEQ);
    pose[0] = IN(X_M);
    pose[1] = IN(Y_M);
    *t_meas = IN(T_RX) - IN(TRACKER_AGE);
    *seq = (long)IN(TRACKER_SEQ);
    return 1;
}

static void watch(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, double now) {
    double gap, t_age;
    int kind;
    if (!st->has_start) {
        st->has_start = 1;
        st->t_start = now;
    }
    if (!st->have_last) {                   /* not one datagram yet: a timeout too (variant 1) */
        gap = now - st->t_start;
        if (gap > CFG(SENSOR_TIMEOUT)) fault(st, BIRTHSIM_FAULT_TIMEOUT, 1.0, NAN, gap, CFG(SENSOR_TIMEOUT));
        return;
    }
    gap = now - st->last_t_rx;
    if (gap > CFG(SENSOR_TIMEOUT)) fault(st, BIRTHSIM_FAULT_TIMEOUT, 0.0, NAN, gap, CFG(SENSOR_TIMEOUT));
    for (kind = 0; kind < N_KINDS; ++kind)
        if (st->sample_bits & (1u << kind))
            fault(st, kind, st->sample_det[kind][0], st->sample_det[kind][1], st->sample_det[kind][2],
                  st->sample_det[kind][3]);
    t_age = st->last_tracker_age + (now - st->last_t_rx);
    if (isfinite(t_age) && t_age > CFG(TRACKER_TIMEOUT))
        fault(st, BIRTHSIM_FAULT_TRACKER_STALE, 0.0, NAN, t_age, CFG(TRACKER_TIMEOUT));
}

/* meas now, F_pneu and K_pneu; the workspace (pose without IKM), stroke and estimate faults; 1 if finite */
static int estimate(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, double now, int has_pose,
                    const double *pose, double t_meas, long seq) {
    static const birthsim_fn k_pneu[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_K_PNEU;
    double q_sample[2] = {NAN, NAN};
    int ok, i;
    ok = birthsim_estimate(&st->est, cfg->sense, cfg->p, has_pose ? pose : NULL, t_meas, seq, now, st->P, st->meas,
                           q_sample);
    if (has_pose) {
        st->y_meas[0] = q_sample[0];
        st->y_meas[1] = q_sample[1];
        if (!all_finite(q_sample, 2)) {         /* asserted now and, with the sample's others, until a new one */
            sample_fault(st, BIRTHSIM_FAULT_WORKSPACE, 0.0, NAN, pose[0], pose[1]);
            fault(st, BIRTHSIM_FAULT_WORKSPACE, 0.0, NAN, pose[0], pose[1]);
        }
    }
    if (ok) {
        casadi_real P_c[4], q_c[2], F_c[2], F_pext[2], K_c[2];
        const casadi_real *args[3];
        casadi_real *res[2];
        to_c(P_c, st->P, 4);
        to_c(q_c, st->meas + BIRTHSIM_MEAS_G_Q, 2);
        args[0] = P_c; args[1] = cfg->p; res[0] = F_c; res[1] = F_pext;
        if (call(birthsim_f_pneu, args, 2, res, 2)) fill(st->F_pneu, 2, NAN);
        else from_c(st->F_pneu, F_c, 2);
        args[0] = q_c; args[1] = P_c; args[2] = cfg->p; res[0] = K_c;
        if (call(k_pneu[(int)CFG(CONTROLLER)], args, 3, res, 1)) fill(st->K_pneu, 2, NAN);
        else from_c(st->K_pneu, K_c, 2);
    }
    if (all_finite(st->meas, BIRTHSIM_MEAS_N)) {
        for (i = 0; i < 2; ++i) {
            const double lim = (double)cfg->p[i ? BIRTHSIM_P_L2 : BIRTHSIM_P_L1] / 2.0 - CFG(STROKE_MARGIN);
            if (fabs(st->meas[i]) > lim) fault(st, BIRTHSIM_FAULT_STROKE, 0.0, i, st->meas[i], lim);
        }
        return 1;
    }
    if (st->have_last) fault(st, BIRTHSIM_FAULT_NAN, 1.0, NAN, NAN, NAN);
    return 0;
}

/* End-stop contact by the estimate (the controllers' rule, models/antiwindup.py at_end_stop): cylinder i within
 * ctl_aw_stop_margin of +l_i/2 (+1) or -l_i/2 (-1) begins a contact, which ends once the estimate is
 * stop_hysteresis farther (one contact, one begin and one end, whatever the estimate's scatter); an end_stop
 * event at each change (the end first, then the begin), a = the cylinder, b = the stop, why = 1 begins / 0 ends,
 * value = the position.  Only on a finite estimate: without one the contact state is kept. */
static void end_stops(const birthsim_tick_cfg *cfg, birthsim_tick_state *st) {
    int i;
    if (!all_finite(st->meas, BIRTHSIM_MEAS_N)) return;
    for (i = 0; i < 2; ++i) {
        const double half = (double)cfg->p[i ? BIRTHSIM_P_L2 : BIRTHSIM_P_L1] / 2.0;
        const double margin = (double)cfg->p[BIRTHSIM_P_CTL_AW_STOP_MARGIN], y = st->meas[BIRTHSIM_MEAS_G_Q + i];
        const double hold = st->stop[i] ? CFG(STOP_HYSTERESIS) : 0.0;
        const int now = y >= half - margin - hold ? 1 : (y <= -half + margin + hold ? -1 : 0);
        if (now == st->stop[i]) continue;
        if (st->stop[i]) event(st, BIRTHSIM_TICK_EV_END_STOP, i + 1, st->stop[i], 0.0, y);
        if (now) event(st, BIRTHSIM_TICK_EV_END_STOP, i + 1, now, 1.0, y);
        st->stop[i] = now;
    }
}

static void cmd_result(double *out, int result, double index, double value, double bound) {
    OUT(CMD_RESULT) = result;
    OUT(CMD_INDEX) = index;
    OUT(CMD_VALUE) = value;
    OUT(CMD_BOUND) = bound;
}

/* set: a new schedule, checked along the rest of the reference */
static void cmd_set(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *cmd, double t,
                    double *out) {
    const unsigned long given = (unsigned long)cmd[BIRTHSIM_TICK_CMD_GIVEN];
    double sched[BIRTHSIM_SCHED_N];
    int i;
    for (i = 0; i < BIRTHSIM_SCHED_N; ++i)
        sched[i] = given & (1ul << i) ? cmd[BIRTHSIM_TICK_CMD_G_SCHED + i] : st->sched[i];
    if (check_rest(cfg, st, t, sched, out + BIRTHSIM_TICK_OUT_G_CMD_CHK)) {
        cmd_result(out, BIRTHSIM_TICK_RESULT_CHECK, NAN, NAN, NAN);
        return;
    }
    memcpy(st->sched, sched, sizeof sched);
    cmd_result(out, BIRTHSIM_TICK_RESULT_OK, NAN, NAN, NAN);
}

/* ref: a C^3 move from where the reference is now to a new target */
static void cmd_ref(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *cmd, double t,
                    double *out) {
    static const int slot[4] = {BIRTHSIM_TICK_CMD_X, BIRTHSIM_TICK_CMD_Y, BIRTHSIM_TICK_CMD_K_PNEUD1,
                                BIRTHSIM_TICK_CMD_K_PNEUD2};
    const unsigned long given = (unsigned long)cmd[BIRTHSIM_TICK_CMD_GIVEN];
    const int v0 = BIRTHSIM_TICK_CMD_G_VALUES, i_dur = BIRTHSIM_TICK_CMD_DURATION - v0;
    double target[4], dur, jet[8], K_now[2], dK[2];
    int i;
    if (moving(st, t)) {
        cmd_result(out, BIRTHSIM_TICK_RESULT_MOVING, NAN, NAN, NAN);
        return;
    }
    target[0] = st->pos1[0]; target[1] = st->pos1[1]; target[2] = st->K1[0]; target[3] = st->K1[1];
    for (i = 0; i < 4; ++i)
        if (given & (1ul << (slot[i] - v0))) {
            const double v = cmd[slot[i]];
            if (!isfinite(v)) {
                cmd_result(out, BIRTHSIM_TICK_RESULT_NOT_FINITE, slot[i] - v0, v, NAN);
                return;
            }
            target[i] = v;
        }
    for (i = 0; i < 2; ++i)
        if (!(isfinite(target[2 + i]) && 0.0 < target[2 + i] && target[2 + i] <= CFG(K_PNEUD_MAX))) {
            cmd_result(out, BIRTHSIM_TICK_RESULT_K_RANGE, i, target[2 + i], CFG(K_PNEUD_MAX));
            return;
        }
    dur = given & (1ul << i_dur) ? cmd[BIRTHSIM_TICK_CMD_DURATION] : 0.0;
    if (!(isfinite(dur) && 0.0 <= dur && dur <= CFG(REF_DURATION_MAX))) {
        cmd_result(out, BIRTHSIM_TICK_RESULT_DURATION, NAN, dur, CFG(REF_DURATION_MAX));
        return;
    }
    if (straight_move(cfg, st, st->pos1, target, dur, &dur, out + BIRTHSIM_TICK_OUT_G_CMD_CHK)) {
        cmd_result(out, BIRTHSIM_TICK_RESULT_CHECK, NAN, NAN, NAN);
        return;
    }
    if (dur > CFG(REF_DURATION_MAX)) {
        cmd_result(out, BIRTHSIM_TICK_RESULT_TOO_LONG, NAN, dur, CFG(REF_DURATION_MAX));
        return;
    }
    ref_at(st, t, jet, K_now, dK);
    start_move(st, jet, K_now, target, target + 2, t, dur);
    OUT(CMD_DURATION) = dur;
    cmd_result(out, BIRTHSIM_TICK_RESULT_OK, NAN, NAN, NAN);
}

static void command(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *cmd, double t,
                    double *out) {
    const int kind = cmd ? (int)cmd[BIRTHSIM_TICK_CMD_KIND] : BIRTHSIM_TICK_CMD_NONE;
    OUT(CMD_STATE) = st->state;
    OUT(CMD_DURATION) = NAN;
    cmd_result(out, BIRTHSIM_TICK_RESULT_OK, NAN, NAN, NAN);
    chk_clear(out + BIRTHSIM_TICK_OUT_G_CMD_CHK);
    switch (kind) {
    case BIRTHSIM_TICK_CMD_NONE:
        return;
    case BIRTHSIM_TICK_CMD_SET:
        cmd_set(cfg, st, cmd, t, out);
        return;
    case BIRTHSIM_TICK_CMD_REF:
        cmd_ref(cfg, st, cmd, t, out);
        return;
    case BIRTHSIM_TICK_CMD_RESET:              /* re-arm if no fault is active now */
        if (st->state == BIRTHSIM_LOOP_STOP) cmd_result(out, BIRTHSIM_TICK_RESULT_RESET_STOPPING, NAN, NAN, NAN);
        else if (st->active) cmd_result(out, BIRTHSIM_TICK_RESULT_RESET_ACTIVE, NAN, st->active, NAN);
        else if (st->state == BIRTHSIM_LOOP_RUN) cmd_result(out, BIRTHSIM_TICK_RESULT_RESET_RUNNING, NAN, NAN, NAN);
        else {
            st->latched = 0;
            set_state(st, BIRTHSIM_LOOP_WAIT, BIRTHSIM_TICK_WHY_RESET, 0.0);
            cmd_result(out, BIRTHSIM_TICK_RESULT_RESET_DONE, NAN, NAN, NAN);
        }
        return;
    case BIRTHSIM_TICK_CMD_SAFE:               /* the operator's safe state, latched until a reset */
        fault(st, BIRTHSIM_FAULT_OPERATOR, 0.0, NAN, NAN, NAN);
        cmd_result(out, BIRTHSIM_TICK_RESULT_SAFE_LATCHED, NAN, NAN, NAN);
        return;
    default:
        cmd_result(out, BIRTHSIM_TICK_RESULT_BAD_KIND, NAN, kind, NAN);
    }
}

/* entering RUN: integrators to zero, the tare, the reference moves from where the robot is; 0 or a check code */
static int arm(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, double t, double *out) {
    double pos_now[2], K_now[2], dur;
    casadi_real q_c[2], pos_c[2];
    const casadi_real *args[2];
    casadi_real *res[1];
    int i, code;
    for (i = 0; i < BIRTHSIM_XI_N; ++i) st->xi[i] = 0.0;
    if (!st->tared && st->tare_n) {
        /* the line's output at gauge 0 is v_zero: what is left is each sensor's offset */
        for (i = 0; i < 4; ++i)
            st->p_offset[i] = (st->tare_sum[i] / (double)st->tare_n - CFG(P_V_ZERO)) * CFG(P_SPAN) / CFG(P_V_SPAN);
        st->tared = 1;
        event(st, BIRTHSIM_TICK_EV_TARE, (double)st->tare_n, 0.0, 0.0, 0.0);
    }
    to_c(q_c, st->meas + BIRTHSIM_MEAS_G_Q, 2);
    args[0] = q_c; args[1] = cfg->p; res[0] = pos_c;
    if (call(birthsim_fkm, args, 2, res, 1)) fill(pos_now, 2, NAN);
    else from_c(pos_now, pos_c, 2);
    for (i = 0; i < 2; ++i) {
        K_now[i] = isfinite(st->K_pneu[i]) ? st->K_pneu[i] : st->K1[i];
        K_now[i] = fmin(fmax(K_now[i], CFG(K_PNEUD_MIN)), CFG(K_PNEUD_MAX));
    }
    code = straight_move(cfg, st, pos_now, st->pos1, 0.0, &dur, out + BIRTHSIM_TICK_OUT_G_ARM_CHK);
    if (code) return code;
    start_move(st, pos_now, K_now, st->pos1, st->K1, t, dur);
    OUT(ARM_X) = pos_now[0]; OUT(ARM_Y) = pos_now[1]; OUT(ARM_K1) = K_now[0]; OUT(ARM_K2) = K_now[1];
    OUT(ARM_DURATION) = dur;
    event(st, BIRTHSIM_TICK_EV_ARM, 0.0, 0.0, 0.0, dur);
    return 0;
}

static void write_out(const birthsim_tick_cfg *cfg, const birthsim_tick_state *st, double *out) {
    int i;
    OUT(STATE) = st->state;
    OUT(ACTIVE) = st->active;
    OUT(LATCHED) = st->latched;
    OUT(N_EVENTS) = st->n_ev;
    for (i = 0; i < N_KINDS; ++i) memcpy(out + BIRTHSIM_TICK_OUT_G_FAULTS + 4 * i, st->det[i], sizeof st->det[i]);
    memcpy(out + BIRTHSIM_TICK_OUT_G_P, st->P, sizeof st->P);
    memcpy(out + BIRTHSIM_TICK_OUT_G_P_OFFSET, st->p_offset, sizeof st->p_offset);
    OUT(TARE_N) = (double)st->tare_n;
    memcpy(out + BIRTHSIM_TICK_OUT_G_MEAS, st->meas, sizeof st->meas);
    memcpy(out + BIRTHSIM_TICK_OUT_G_Y_M, st->y_meas, sizeof st->y_meas);
    memcpy(out + BIRTHSIM_TICK_OUT_G_F_PNEU, st->F_pneu, sizeof st->F_pneu);
    OUT(STOP1) = st->stop[0];
    OUT(STOP2) = st->stop[1];
    memcpy(out + BIRTHSIM_TICK_OUT_G_K_PNEU, st->K_pneu, sizeof st->K_pneu);
    if (st->ref_valid) {
        memcpy(out + BIRTHSIM_TICK_OUT_G_POS_D, st->ref_pos, sizeof st->ref_pos);
        memcpy(out + BIRTHSIM_TICK_OUT_G_REF, st->ref, sizeof st->ref);
    } else {
        fill(out + BIRTHSIM_TICK_OUT_G_POS_D, 2, NAN);
        fill(out + BIRTHSIM_TICK_OUT_G_REF, BIRTHSIM_REF_N, NAN);
    }
    memcpy(out + BIRTHSIM_TICK_OUT_G_SCHED, st->sched, sizeof st->sched);
    memcpy(out + BIRTHSIM_TICK_OUT_G_XI, st->xi, sizeof st->xi);
    OUT(TARGET_X) = st->pos1[0]; OUT(TARGET_Y) = st->pos1[1];
    OUT(TARGET_K1) = st->K1[0]; OUT(TARGET_K2) = st->K1[1];
    OUT(MOVE_T0) = st->t0; OUT(MOVE_T) = st->T;
    (void)cfg;
}

static void out_begin(birthsim_tick_state *st, double *out, double *events) {
    fill(out, BIRTHSIM_TICK_OUT_N, NAN);
    st->ev = events;
    st->n_ev = 0;
    if (events) fill(events, BIRTHSIM_TICK_EVENTS_MAX * BIRTHSIM_TICK_EVENT_N, 0.0);
    OUT(STATE_BEFORE) = st->state;
    chk_clear(out + BIRTHSIM_TICK_OUT_G_ARM_CHK);
}

/* ---------------------------------------------------------------- one tick */
int birthsim_tick(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *in, const double *cmd,
                  double *out, double *events) {
    static const birthsim_fn controllers[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_FUNCTIONS;
    const double t = IN(T), now = IN(NOW), k = IN(K);
    double pose[2] = {NAN, NAN}, t_meas = 0.0, U[4], xi_dot[BIRTHSIM_XI_N], ctl_z[BIRTHSIM_Z_N];
    double ctl_gains[BIRTHSIM_GAINS_N], ctl_f_hat[BIRTHSIM_F_HAT_N], ctl_aw[BIRTHSIM_AW_N], U_raw[4];
    long seq = 0;
    int has_pose, finite, state, state_before, run = 0, called = 0, i;
    if (!cfg || !st || !in || !out) return -1;
    out_begin(st, out, events);
    begin(st);
    packet_faults(cfg, st, in, out);
    has_pose = take_sample(cfg, st, in, pose, &t_meas, &seq);
    watch(cfg, st, now);
    finite = estimate(cfg, st, now, has_pose, pose, t_meas, seq);
    end_stops(cfg, st);
    /* commands after every fault check of this tick: a reset is judged against all faults active now */
    command(cfg, st, cmd, t, out);
    fill(ctl_z, BIRTHSIM_Z_N, NAN);
    fill(xi_dot, BIRTHSIM_XI_N, NAN);
    fill(ctl_gains, BIRTHSIM_GAINS_N, NAN);
    fill(ctl_f_hat, BIRTHSIM_F_HAT_N, NAN);
    fill(ctl_aw, BIRTHSIM_AW_N, NAN);
    /* the controller runs on a finite estimate only (never on the NaN of a loop without data) */
    if (st->state == BIRTHSIM_LOOP_RUN && !st->active && finite && !reference(cfg, st, t)) {
        casadi_real meas_c[BIRTHSIM_MEAS_N], sched_c[BIRTHSIM_SCHED_N], xi_c[BIRTHSIM_XI_N], U_c[4],
            xi_dot_c[BIRTHSIM_XI_N], z_c[BIRTHSIM_Z_N], u_at[4], q_req[4], q_sat[4], gains_c[BIRTHSIM_GAINS_N],
            f_hat_c[BIRTHSIM_F_HAT_N], aw_c[BIRTHSIM_AW_N];
        const casadi_real *args[6];
        casadi_real *res[9];
        to_c(meas_c, st->meas, BIRTHSIM_MEAS_N);
        to_c(sched_c, st->sched, BIRTHSIM_SCHED_N);
        to_c(xi_c, st->xi, BIRTHSIM_XI_N);
        args[0] = meas_c; args[1] = st->ref_c; args[2] = sched_c; args[3] = xi_c; args[4] = cfg->valve_map;
        args[5] = cfg->p;
        res[0] = U_c; res[1] = xi_dot_c; res[2] = z_c; res[3] = u_at; res[4] = q_req; res[5] = q_sat;
        res[6] = gains_c; res[7] = f_hat_c; res[8] = aw_c;
        called = 1;
        if (call(controllers[(int)CFG(CONTROLLER)], args, 6, res, 9)) {
            fill(U_raw, 4, NAN);
        } else {
            from_c(U_raw, U_c, 4);
            from_c(xi_dot, xi_dot_c, BIRTHSIM_XI_N);
            from_c(ctl_z, z_c, BIRTHSIM_Z_N);
            from_c(ctl_gains, gains_c, BIRTHSIM_GAINS_N);
            from_c(ctl_f_hat, f_hat_c, BIRTHSIM_F_HAT_N);
            from_c(ctl_aw, aw_c, BIRTHSIM_AW_N);
        }
        if (!all_finite(U_raw, 4) || !all_finite(xi_dot, BIRTHSIM_XI_N)) {
            fault(st, BIRTHSIM_FAULT_CONTROLLER, U_raw[0], U_raw[1], U_raw[2], U_raw[3]);
        } else {
            for (i = 0; i < 4; ++i) U[i] = fmin(fmax(U_raw[i], CFG(U_MIN)), CFG(U_MAX));
            run = 1;
        }
    }
    /* the supervisor; arming on entering RUN (a failed arming is a workspace fault) */
    state_before = st->state;
    state = end_tick(cfg, st, t, 0);
    OUT(RISING) = st->active & ~st->prev;
    if (state == BIRTHSIM_LOOP_RUN && state_before != BIRTHSIM_LOOP_RUN && finite && arm(cfg, st, t, out)) {
        begin(st);
        fault(st, BIRTHSIM_FAULT_WORKSPACE, 1.0, NAN, NAN, NAN);
        state = end_tick(cfg, st, t, 1);
        OUT(RISING) = (unsigned)OUT(RISING) | (st->active & ~st->prev);
    }
    /* the integrators over the periods since the last tick that ran (missed ticks included) */
    if (state == BIRTHSIM_LOOP_RUN && run) {
        const double steps = st->has_k_prev ? k - st->k_prev : 1.0;
        for (i = 0; i < BIRTHSIM_XI_N; ++i) st->xi[i] += CFG(PERIOD) * (steps > 1.0 ? steps : 1.0) * xi_dot[i];
        st->has_k_prev = 1;
        st->k_prev = k;
    } else {
        run = 0;
        st->has_k_prev = 0;
        for (i = 0; i < 4; ++i) U[i] = CFG(U_SAFE);
    }
    write_out(cfg, st, out);
    OUT(MOVING) = moving(st, t);
    OUT(RUN) = run;
    OUT(CTL_CALLED) = called;
    memcpy(out + BIRTHSIM_TICK_OUT_G_U, U, sizeof U);
    memcpy(out + BIRTHSIM_TICK_OUT_G_XI_DOT, xi_dot, sizeof xi_dot);
    memcpy(out + BIRTHSIM_TICK_OUT_G_Z, ctl_z, sizeof ctl_z);
    memcpy(out + BIRTHSIM_TICK_OUT_G_GAINS, ctl_gains, sizeof ctl_gains);
    memcpy(out + BIRTHSIM_TICK_OUT_G_F_HAT, ctl_f_hat, sizeof ctl_f_hat);
    memcpy(out + BIRTHSIM_TICK_OUT_G_AW, ctl_aw, sizeof ctl_aw);
    st->ev = NULL;
    return (int)st->active;
}

int birthsim_tick_fault(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, int kind, double t,
                        double *out, double *events) {
    int i;
    if (!cfg || !st || !out || kind < 0 || kind >= N_KINDS) return -1;
    out_begin(st, out, events);
    begin(st);
    fault(st, kind, 0.0, NAN, NAN, NAN);
    end_tick(cfg, st, t, 0);
    OUT(RISING) = st->active & ~st->prev;
    write_out(cfg, st, out);
    OUT(MOVING) = moving(st, t);
    OUT(RUN) = 0;
    OUT(CTL_CALLED) = 0;
    for (i = 0; i < 4; ++i) out[BIRTHSIM_TICK_OUT_G_U + i] = CFG(U_SAFE);
    st->ev = NULL;
    return (int)st->active;
}

int birthsim_tick_command(const birthsim_tick_cfg *cfg, birthsim_tick_state *st, const double *cmd, double t,
                          double *out, double *events) {
    if (!cfg || !st || !out) return -1;
    out_begin(st, out, events);
    command(cfg, st, cmd, t, out);
    write_out(cfg, st, out);
    OUT(MOVING) = moving(st, t);
    OUT(N_EVENTS) = st->n_ev;
    st->ev = NULL;
    return (int)OUT(CMD_RESULT);
}
