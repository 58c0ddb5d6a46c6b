/*
 * birthsim closed loop with a microcontroller's controller (host): the host simulator's driver
 * (birthsim_simulate of birthsim_sim.c, the double plant of the generated RK4 step and its packed
 * valve map) around the controllers as a firmware computes them (casadi_real of the firmware's
 * precision, the compiled-in inverse map of birthsim_mcu_vmap.c).
 *
 * The firmware's generated code and lookup are one relocatable object whose symbols carry the
 * prefix fw_ (birthsim_codegen.mcu.build_closed_loop); birthsim_sim.c is compiled with each
 * birthsim_<controller> renamed bsm_fw_<controller>, defined here: the double inputs rounded to
 * casadi_real, the firmware's controller, its outputs widened back.
 *
 * `closed_loop in.bin out.bin`: in.bin holds, as doubles, controller id, n_periods, n_sub, h,
 * p_plant, p_ctl, map_plant (packed), x, xi, then ref, sched and fext (n_periods rows each);
 * out.bin receives status, n_done, x, xi and the n_done log rows (layout log).
 */
#include <stdio.h>
#include <stdlib.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_sim.h"
#include "birthsim_vmap_layout.h"

#ifndef FW_REAL
#define FW_REAL float
#endif
typedef FW_REAL fw_real;

#define FW_N_IN 6
#define FW_N_OUT 9
static const int in_n[FW_N_IN] = {BIRTHSIM_MEAS_N, BIRTHSIM_REF_N, BIRTHSIM_SCHED_N, BIRTHSIM_XI_N, 0, BIRTHSIM_P_N};
static const int out_n[FW_N_OUT] = {BIRTHSIM_VOLTAGES_N, BIRTHSIM_XI_N, BIRTHSIM_Z_N, BIRTHSIM_U_AT_N,
                                    BIRTHSIM_Q_REQ_N, BIRTHSIM_Q_SAT_N, BIRTHSIM_GAINS_N,
                                    BIRTHSIM_F_HAT_N, BIRTHSIM_AW_N};

typedef int (*fw_fn)(const fw_real **arg, fw_real **res, int *iw, fw_real *w, int mem);

static int fw_call(fw_fn f, const double **arg, double **res) {
    static fw_real in[FW_N_IN][BIRTHSIM_P_N], out[FW_N_OUT][BIRTHSIM_P_N], w[4096];
    static int iw[64];
    const fw_real *a[16] = {0};
    fw_real *r[16] = {0};
    int i, j;
    for (i = 0; i < FW_N_IN; ++i) {
        for (j = 0; j < in_n[i]; ++j) in[i][j] = (fw_real)arg[i][j];
        a[i] = in_n[i] ? in[i] : 0;   /* the valve map: the firmware's own, compiled in */
    }
    for (i = 0; i < FW_N_OUT; ++i) r[i] = out[i];
    if (f(a, r, iw, w, 0)) return 1;
    for (i = 0; i < FW_N_OUT; ++i)
        if (res[i])
            for (j = 0; j < out_n[i]; ++j) res[i][j] = (double)out[i][j];
    return 0;
}

#define FW_CONTROLLER(name)                                                                            \
    int fw_birthsim_##name(const fw_real **arg, fw_real **res, int *iw, fw_real *w, int mem);         \
    int bsm_fw_##name(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem) { \
        (void)iw; (void)w; (void)mem;                                                                  \
        return fw_call(fw_birthsim_##name, arg, res);                                                 \
    }
FW_CONTROLLER(backstepping)
FW_CONTROLLER(impedance)
FW_CONTROLLER(backstepping_full)

static double *read_doubles(FILE *f, long n) {
    double *a = malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    if (!a || fread(a, sizeof(double), (size_t)n, f) != (size_t)n) {
        fprintf(stderr, "closed_loop: input too short\n");
        exit(2);
    }
    return a;
}

int main(int argc, char **argv) {
    FILE *fi, *fo;
    double *hdr, *p_plant, *p_ctl, *map_plant, *x, *xi, *ref, *sched, *fext, *log, st[2];
    long n, n_done = 0;
    int status;
    if (argc != 3 || !(fi = fopen(argv[1], "rb")) || !(fo = fopen(argv[2], "wb"))) {
        fprintf(stderr, "usage: closed_loop in.bin out.bin\n");
        return 2;
    }
    hdr = read_doubles(fi, 4);
    n = (long)hdr[1];
    p_plant = read_doubles(fi, BIRTHSIM_P_N);
    p_ctl = read_doubles(fi, BIRTHSIM_P_N);
    map_plant = read_doubles(fi, BIRTHSIM_VMAP_N);
    x = read_doubles(fi, BIRTHSIM_STATE_N);
    xi = read_doubles(fi, BIRTHSIM_XI_N);
    ref = read_doubles(fi, n * BIRTHSIM_REF_N);
    sched = read_doubles(fi, n * BIRTHSIM_SCHED_N);
    fext = read_doubles(fi, n * BIRTHSIM_FORCE_N);
    log = calloc((size_t)(n > 0 ? n : 1), sizeof(double) * BIRTHSIM_LOG_N);
    if (!log) return 2;
    /* map_ctl: the host driver checks it; the firmware's controller reads its own table */
    status = birthsim_simulate((int)hdr[0], n, (long)hdr[2], hdr[3], p_plant, p_ctl, map_plant, map_plant, x, xi,
                               ref, sched, fext, NULL, NULL, NULL, log, &n_done);
    st[0] = status;
    st[1] = (double)n_done;
    fwrite(st, sizeof(double), 2, fo);
    fwrite(x, sizeof(double), BIRTHSIM_STATE_N, fo);
    fwrite(xi, sizeof(double), BIRTHSIM_XI_N, fo);
    fwrite(log, sizeof(double), (size_t)n_done * BIRTHSIM_LOG_N, fo);
    fclose(fi);
    return fclose(fo) ? 2 : 0;
}
