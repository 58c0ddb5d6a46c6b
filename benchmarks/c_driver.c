/*
 * birthsim benchmark path 4: the pure C cost of a closed-loop run (no Python in the loop).
 *
 * Built by `python -m birthsim.bench` (make bench) with the library's own compiler flags
 * against the generated C (generated/birthsim_gen.c, birthsim_sim.c) into build/bench/c_driver;
 * timed here with clock_gettime.
 *
 *     c_driver INPUT.bin
 *
 * INPUT.bin, written by the bench (native byte order):
 *     int64  magic 0x314e454248534242 ("BBSHBEN1"), n_periods, n_sub, n_params,
 *            controller (0 backstepping, 1 impedance), repeats, n_calls, call_repeats
 *     double h, p_plant[n_params], p_ctl[n_params], x0[BIRTHSIM_STATE_N],
 *            ref[n_periods * BIRTHSIM_REF_N], sched[n_periods * BIRTHSIM_SCHED_N], fext[n_periods * BIRTHSIM_FORCE_N],
 *            map_plant[BIRTHSIM_VMAP_N], map_ctl[BIRTHSIM_VMAP_N] (the packed valve maps, birthsim_vmap.h)
 *
 * Does, and reports as one JSON object on stdout:
 *  - `repeats` timed runs of birthsim_simulate over all n_periods in one call (after one
 *    untimed warm-up run), each from x0 with a freshly allocated, zeroed log, as the
 *    Python simulator does (wall and process CPU time); final state, status and periods
 *    done of the last run;
 *  - the same work split in two (`call_repeats` times each): the controller alone replayed
 *    on the logged measurements and integrators of every period, and the plant alone
 *    replayed (n_sub calls of the run's plant step, birthsim_plant_step_fn) from the logged
 *    state and voltages of every period: what each half costs inside the loop;
 *  - `call_repeats` blocks of n_calls calls of the controller alone and of one plant step
 *    alone on one fixed input (the run's final state): ns per call, everything in cache;
 *  - peak memory of this process: getrusage ru_maxrss and /proc/self/status VmHWM (kB).
 *    On Linux ru_maxrss of an exec'd child also counts the pre-exec peak of the process
 *    that spawned it (here the Python bench); VmHWM is this program's own.
 */
#define _POSIX_C_SOURCE 200112L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <sys/resource.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_controllers.h"
#include "birthsim_sim.h"
#include "birthsim_vmap.h"

#define MAGIC 0x314e454248534242LL
#define MAX_REPEATS 1000

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static long vm_hwm_kb(void)
{
    char line[256];
    long kb = -1;
    FILE *f = fopen("/proc/self/status", "r");
    if (!f) return -1;
    while (fgets(line, sizeof line, f))
        if (strncmp(line, "VmHWM:", 6) == 0) { kb = strtol(line + 6, NULL, 10); break; }
    fclose(f);
    return kb;
}

static int read_doubles(FILE *f, double *dst, long n)
{
    return fread(dst, sizeof(double), (size_t)n, f) == (size_t)n;
}

static void print_array(const char *name, const double *a, long n, int last)
{
    long i;
    printf("\"%s\": [", name);
    for (i = 0; i < n; ++i) printf("%s%.17g", i ? ", " : "", a[i]);
    printf("]%s\n", last ? "" : ",");
}

int main(int argc, char **argv)
{
    int64_t hdr[8];
    long n, n_sub, n_par, repeats, n_calls, call_repeats, r;
    int ctl_id, status = 0;
    double h, *p_plant, *p_ctl, x0[BIRTHSIM_STATE_N], *ref, *sched, *fext, *map_plant, *map_ctl;
    double x[BIRTHSIM_STATE_N], xi[BIRTHSIM_XI_N], runs[MAX_REPEATS], cpu[MAX_REPEATS], ctl_ns[MAX_REPEATS], step_ns[MAX_REPEATS];
    double ctl_replay[MAX_REPEATS], plant_replay[MAX_REPEATS], imex_ns[MAX_REPEATS], *logbuf = NULL;
    long n_done = 0;
    FILE *f;
    struct rusage ru;

    if (argc != 2) {
        fprintf(stderr, "usage: %s INPUT.bin\n", argv[0]);
        return 2;
    }
    f = fopen(argv[1], "rb");
    if (!f || fread(hdr, sizeof hdr, 1, f) != 1 || hdr[0] != MAGIC) {
        fprintf(stderr, "%s: cannot read a bench input file\n", argv[1]);
        return 2;
    }
    n = (long)hdr[1]; n_sub = (long)hdr[2]; n_par = (long)hdr[3]; ctl_id = (int)hdr[4];
    repeats = (long)hdr[5]; n_calls = (long)hdr[6]; call_repeats = (long)hdr[7];
    if (n < 1 || n_sub < 1 || n_par < 1 || ctl_id < 0 || ctl_id >= BIRTHSIM_N_CONTROLLERS || repeats < 1 || repeats > MAX_REPEATS || n_calls < 1
        || call_repeats < 1 || call_repeats > MAX_REPEATS) {
        fprintf(stderr, "%s: bad header\n", argv[1]);
        return 2;
    }
    p_plant = malloc(sizeof(double) * (size_t)n_par);
    p_ctl = malloc(sizeof(double) * (size_t)n_par);
    ref = malloc(sizeof(double) * (size_t)(n * BIRTHSIM_REF_N));
    sched = malloc(sizeof(double) * (size_t)(n * BIRTHSIM_SCHED_N));
    fext = malloc(sizeof(double) * (size_t)(n * BIRTHSIM_FORCE_N));
    map_plant = malloc(sizeof(double) * BIRTHSIM_VMAP_N);
    map_ctl = malloc(sizeof(double) * BIRTHSIM_VMAP_N);
    if (!p_plant || !p_ctl || !ref || !sched || !fext || !map_plant || !map_ctl || fread(&h, sizeof h, 1, f) != 1
        || !read_doubles(f, p_plant, n_par) || !read_doubles(f, p_ctl, n_par) || !read_doubles(f, x0, BIRTHSIM_STATE_N)
        || !read_doubles(f, ref, n * BIRTHSIM_REF_N) || !read_doubles(f, sched, n * BIRTHSIM_SCHED_N)
        || !read_doubles(f, fext, n * BIRTHSIM_FORCE_N) || !read_doubles(f, map_plant, BIRTHSIM_VMAP_N)
        || !read_doubles(f, map_ctl, BIRTHSIM_VMAP_N)) {
        fprintf(stderr, "%s: truncated input\n", argv[1]);
        return 2;
    }
    fclose(f);

    /* closed-loop runs: one warm-up, then `repeats` timed */
    for (r = -1; r < repeats; ++r) {
        double t0, c0;
        free(logbuf);
        logbuf = calloc((size_t)(n * BIRTHSIM_LOG_N), sizeof(double));
        if (!logbuf) { fprintf(stderr, "out of memory\n"); return 2; }
        memcpy(x, x0, sizeof x);
        memset(xi, 0, sizeof xi);
        t0 = now();
        c0 = cpu_now();
        status = birthsim_simulate(ctl_id, n, n_sub, h, p_plant, p_ctl, map_plant, map_ctl, x, xi, ref, sched, fext,
                                   NULL, NULL, NULL, logbuf, &n_done);
        if (r >= 0) {
            runs[r] = now() - t0;
            cpu[r] = cpu_now() - c0;
        }
    }

    /* per-call costs of the controller and of one plant step, on the final state */
    {
        casadi_int iw[BIRTHSIM_SZ_IW];
        casadi_real w[BIRTHSIM_SZ_W];
        const casadi_real *arg[BIRTHSIM_SZ_ARG];
        casadi_real *res[BIRTHSIM_SZ_RES];
        static const birthsim_fn controllers[BIRTHSIM_N_CONTROLLERS] = BIRTHSIM_CONTROLLER_FUNCTIONS;
        static const int meas_from_state[BIRTHSIM_MEAS_N] = BIRTHSIM_MEAS_FROM_STATE;
        double meas[BIRTHSIM_MEAS_N], U[BIRTHSIM_VOLTAGES_N], xi_dot[BIRTHSIM_XI_N], z[BIRTHSIM_Z_N];
        double u_AT[BIRTHSIM_U_AT_N], q_req[BIRTHSIM_Q_REQ_N], q_sat[BIRTHSIM_Q_SAT_N], gains[BIRTHSIM_GAINS_N];
        double f_hat[BIRTHSIM_F_HAT_N], aw[BIRTHSIM_AW_N];
        double xs[BIRTHSIM_STATE_N], x_next[BIRTHSIM_STATE_N];
        double xi0[BIRTHSIM_XI_N] = {0.0}, sink = 0.0;
        const double *ref_k = ref + (n - 1) * BIRTHSIM_REF_N, *sched_k = sched + (n - 1) * BIRTHSIM_SCHED_N;
        const double *f_k = fext + (n - 1) * BIRTHSIM_FORCE_N;
        birthsim_fn ctl = controllers[ctl_id];
        long c;
        int i;
        /* the run replayed in two halves: controller alone, plant alone, on the logged inputs */
        for (r = 0; r < call_repeats; ++r) {
            double t0 = now();
            long k;
            for (k = 0; k < n_done; ++k) {
                const double *row = logbuf + k * BIRTHSIM_LOG_N;
                for (i = 0; i < BIRTHSIM_MEAS_N; ++i) meas[i] = row[BIRTHSIM_LOG_G_X + meas_from_state[i]];
                arg[0] = meas; arg[1] = ref + k * BIRTHSIM_REF_N; arg[2] = sched + k * BIRTHSIM_SCHED_N;
                arg[3] = row + BIRTHSIM_LOG_G_XI; arg[4] = map_ctl; arg[5] = p_ctl;
                res[0] = U; res[1] = xi_dot; res[2] = z; res[3] = u_AT; res[4] = q_req; res[5] = q_sat; res[6] = gains; res[7] = f_hat;
                res[8] = aw;
                if (ctl(arg, res, iw, w, 0)) return 3;
                sink += U[BIRTHSIM_VOLTAGES_U_P1];
            }
            ctl_replay[r] = now() - t0;
        }
        for (r = 0; r < call_repeats; ++r) {
            double t0 = now();
            long k, s;
            for (k = 0; k < n_done; ++k) {
                const double *row = logbuf + k * BIRTHSIM_LOG_N;
                memcpy(xs, row + BIRTHSIM_LOG_G_X, sizeof xs);
                for (s = 0; s < n_sub; ++s) {
                    arg[0] = xs; arg[1] = row + BIRTHSIM_LOG_G_U; arg[2] = fext + k * BIRTHSIM_FORCE_N; arg[3] = &h;
                    arg[4] = map_plant; arg[5] = p_plant;
                    res[0] = x_next;
                    if (birthsim_plant_step_fn(p_plant)(arg, res, iw, w, 0)) return 3;
                    memcpy(xs, x_next, sizeof xs);
                }
                sink += xs[BIRTHSIM_STATE_Y1];
            }
            plant_replay[r] = now() - t0;
        }
        for (i = 0; i < BIRTHSIM_MEAS_N; ++i) meas[i] = x[meas_from_state[i]];
        memcpy(xs, x, sizeof xs);
        for (r = 0; r < call_repeats; ++r) {
            double t0 = now();
            for (c = 0; c < n_calls; ++c) {
                arg[0] = meas; arg[1] = ref_k; arg[2] = sched_k; arg[3] = xi0; arg[4] = map_ctl; arg[5] = p_ctl;
                res[0] = U; res[1] = xi_dot; res[2] = z; res[3] = u_AT; res[4] = q_req; res[5] = q_sat; res[6] = gains; res[7] = f_hat;
                if (ctl(arg, res, iw, w, 0)) return 3;
                sink += U[BIRTHSIM_VOLTAGES_U_P1];
            }
            ctl_ns[r] = 1e9 * (now() - t0) / (double)n_calls;
        }
        for (r = 0; r < call_repeats; ++r) {
            double t0 = now();
            for (c = 0; c < n_calls; ++c) {
                arg[0] = xs; arg[1] = U; arg[2] = f_k; arg[3] = &h; arg[4] = map_plant; arg[5] = p_plant;
                res[0] = x_next;
                if (birthsim_plant_step_fn(p_plant)(arg, res, iw, w, 0)) return 3;
                sink += x_next[BIRTHSIM_STATE_Y1];
            }
            step_ns[r] = 1e9 * (now() - t0) / (double)n_calls;
        }
        /* one linearly implicit step over a whole control period (birthsim_simulate_with's imex step of an
         * eq. 9 plant; the generic one under LuGre), same input */
        for (r = 0; r < call_repeats; ++r) {
            const double h_period = h * (double)n_sub;
            const birthsim_fn imex = p_plant[BIRTHSIM_P_FRICTION_LUGRE] > 0.5 ? birthsim_plant_step_imex
                                                                               : birthsim_plant_step_imex_eq9;
            double t0 = now();
            for (c = 0; c < n_calls; ++c) {
                arg[0] = xs; arg[1] = U; arg[2] = f_k; arg[3] = &h_period; arg[4] = map_plant; arg[5] = p_plant;
                res[0] = x_next;
                if (imex(arg, res, iw, w, 0)) return 3;
                sink += x_next[BIRTHSIM_STATE_Y1];
            }
            imex_ns[r] = 1e9 * (now() - t0) / (double)n_calls;
        }
        getrusage(RUSAGE_SELF, &ru);
        printf("{\n\"status\": %d,\n\"n_done\": %ld,\n\"n_periods\": %ld,\n\"n_sub\": %ld,\n", status, n_done, n, n_sub);
        print_array("runs_s", runs, repeats, 0);
        print_array("cpu_s", cpu, repeats, 0);
        print_array("controller_replay_s", ctl_replay, call_repeats, 0);
        print_array("plant_replay_s", plant_replay, call_repeats, 0);
        print_array("controller_call_ns", ctl_ns, call_repeats, 0);
        print_array("plant_step_ns", step_ns, call_repeats, 0);
        print_array("imex_step_ns", imex_ns, call_repeats, 0);
        print_array("x_final", x, BIRTHSIM_STATE_N, 0);
        print_array("xi_final", xi, BIRTHSIM_XI_N, 0);
        printf("\"n_calls\": %ld,\n\"sink\": %.17g,\n\"maxrss_kb\": %ld,\n\"vm_hwm_kb\": %ld\n}\n",
               n_calls, sink, (long)ru.ru_maxrss, vm_hwm_kb());
    }
    free(logbuf); free(p_plant); free(p_ctl); free(ref); free(sched); free(fext); free(map_plant); free(map_ctl);
    return 0;
}
