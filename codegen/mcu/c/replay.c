/*
 * birthsim replay: the controller path of the tick (joint_reference, eqs. 4 and 22; the
 * controller of models/controller_table.py, eqs. 59-67, with the compiled-in inverse valve
 * map) evaluated on recorded ticks, on the microcontroller (QEMU) or on the host.
 *
 * Per tick the inputs are what the controller received in a closed-loop run of the host
 * simulator (meas, ref, sched, xi; layouts of models/layout.py) and the Cartesian reference
 * jet joint_reference maps (pos_jet, 2 x 4 column-major); the outputs are the controller's
 * U, q_sat and xi_dot and joint_reference's q_d, v_d, a_d, j_d (REPLAY_OUT_N values).
 *
 * BSM_HOST undefined (the firmware): the ticks are build/mcu/birthsim_mcu_replay_<name>.c's
 * const arrays; every output is printed as the hexadecimal bits of its casadi_real
 * ("R k h0 h1 ...") through semihosting, then "STACK used reserved" and "END status".
 * BSM_HOST defined: `replay in.bin out.bin` reads p (BIRTHSIM_P_N doubles) and rows of
 * REPLAY_IN_N doubles from in.bin and writes REPLAY_OUT_N doubles per row to out.bin, so the
 * same code replays whole runs in either precision.
 */
#include <string.h>

#include "birthsim_gen.h"
#include "birthsim_sizes.h"
#include "birthsim_mcu_replay.h"

#ifndef BSM_CTL
#define BSM_CTL backstepping
#endif
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define CTL_FN CAT(birthsim_, BSM_CTL)
#define CTL_SZ(what) CAT(CAT(birthsim_, BSM_CTL), _SZ_##what)
#define MAX_(a, b) ((a) > (b) ? (a) : (b))

/* the work arrays of one evaluation (the generated functions' own sizes, not the library's maximum) */
#define N_ARG MAX_(CTL_SZ(ARG), birthsim_joint_reference_SZ_ARG)
#define N_RES MAX_(CTL_SZ(RES), birthsim_joint_reference_SZ_RES)
#define N_IW MAX_(MAX_(CTL_SZ(IW), birthsim_joint_reference_SZ_IW), 1)
#define N_W MAX_(MAX_(CTL_SZ(W), birthsim_joint_reference_SZ_W), 1)
static casadi_int iw[N_IW];
static casadi_real w[N_W];
static const casadi_real *arg[N_ARG];
static casadi_real *res[N_RES];

/* one tick: in (REPLAY_IN_N), p (BIRTHSIM_P_N) -> out (REPLAY_OUT_N); 0 or the failing function's flag */
static int replay_tick(const casadi_real *in, const casadi_real *p, casadi_real *out) {
    memset(arg, 0, sizeof arg);
    memset(res, 0, sizeof res);
    arg[0] = in + REPLAY_IN_MEAS; arg[1] = in + REPLAY_IN_REF; arg[2] = in + REPLAY_IN_SCHED;
    arg[3] = in + REPLAY_IN_XI; arg[4] = 0; /* the valve map is compiled in (birthsim_mcu_vmap.h) */
    arg[5] = p;
    res[0] = out + REPLAY_OUT_U; res[5] = out + REPLAY_OUT_Q_SAT; res[1] = out + REPLAY_OUT_XI_DOT;
    if (CTL_FN(arg, res, iw, w, 0)) return 1;
    memset(arg, 0, sizeof arg);
    memset(res, 0, sizeof res);
    arg[0] = in + REPLAY_IN_JET; arg[1] = p;
    res[0] = out + REPLAY_OUT_JR; res[1] = out + REPLAY_OUT_JR + 2; res[2] = out + REPLAY_OUT_JR + 4;
    res[3] = out + REPLAY_OUT_JR + 6;
    if (birthsim_joint_reference(arg, res, iw, w, 0)) return 2;
    return 0;
}

#ifndef BSM_HOST
#include "birthsim_mcu_rt.h"

static char line[32 + 18 * REPLAY_OUT_N];

static char *put_uint(char *s, unsigned long v) {
    char tmp[12];
    int n = 0;
    do tmp[n++] = (char)('0' + v % 10); while ((v /= 10) && n < 12);
    while (n) *s++ = tmp[--n];
    return s;
}

static char *put_hex(char *s, const casadi_real *x) {
    unsigned char b[sizeof(casadi_real)];
    int i;
    memcpy(b, x, sizeof b);   /* little-endian: the most significant byte last */
    for (i = (int)sizeof b - 1; i >= 0; --i) {
        *s++ = "0123456789abcdef"[b[i] >> 4];
        *s++ = "0123456789abcdef"[b[i] & 15];
    }
    return s;
}

int main(void) {
    casadi_real out[REPLAY_OUT_N];
    int k, j, status = 0;
    unsigned long clk_sum = 0, clk_max = 0;
    char *s;
    bsm_write("BEGIN ");
    bsm_write(birthsim_mcu_map_info);
    bsm_write("\n");
    for (k = 0; k < replay_n; ++k) {
        unsigned long c0 = bsm_clock(), dc;
        int rc = replay_tick(replay_in[k], replay_p, out);
        dc = bsm_clock_elapsed(c0, bsm_clock());
        clk_sum += dc;
        if (dc > clk_max) clk_max = dc;
        s = line;
        *s++ = rc ? 'F' : 'R';
        *s++ = ' ';
        s = put_uint(s, (unsigned long)k);
        for (j = 0; j < REPLAY_OUT_N; ++j) {
            *s++ = ' ';
            s = put_hex(s, out + j);
        }
        *s++ = '\n';
        *s = 0;
        bsm_write(line);
        if (rc) status = 1;
    }
    s = line;
    memcpy(s, "STACK ", 6);
    s = put_uint(s + 6, bsm_stack_used());
    *s++ = ' ';
    s = put_uint(s, bsm_stack_reserved());
    memcpy(s, "\nCLOCK ", 7);
    s = put_uint(s + 7, clk_sum);
    *s++ = ' ';
    s = put_uint(s, clk_max);
    memcpy(s, "\nEND ", 5);
    s = put_uint(s + 5, (unsigned long)status);
    *s++ = '\n';
    *s = 0;
    bsm_write(line);
    return status;
}

#else
#include <stdio.h>
#include <stdlib.h>

int main(int argc, char **argv) {
    FILE *fi, *fo;
    double row[REPLAY_IN_N > BIRTHSIM_P_N ? REPLAY_IN_N : BIRTHSIM_P_N], outd[REPLAY_OUT_N];
    casadi_real p[BIRTHSIM_P_N], in[REPLAY_IN_N], out[REPLAY_OUT_N];
    long k = 0;
    int i;
    if (argc != 3) {
        fprintf(stderr, "usage: %s in.bin out.bin\n", argv[0]);
        return 2;
    }
    fi = fopen(argv[1], "rb");
    fo = fopen(argv[2], "wb");
    if (!fi || !fo || fread(row, sizeof(double), BIRTHSIM_P_N, fi) != BIRTHSIM_P_N) {
        fprintf(stderr, "replay: cannot read %s or write %s\n", argv[1], argv[2]);
        return 2;
    }
    for (i = 0; i < BIRTHSIM_P_N; ++i) p[i] = (casadi_real)row[i];
    while (fread(row, sizeof(double), REPLAY_IN_N, fi) == REPLAY_IN_N) {
        for (i = 0; i < REPLAY_IN_N; ++i) in[i] = (casadi_real)row[i];
        if (replay_tick(in, p, out)) {
            fprintf(stderr, "replay: evaluation failed at row %ld\n", k);
            return 1;
        }
        for (i = 0; i < REPLAY_OUT_N; ++i) outd[i] = (double)out[i];
        if (fwrite(outd, sizeof(double), REPLAY_OUT_N, fo) != REPLAY_OUT_N) return 2;
        ++k;
    }
    fclose(fi);
    return fclose(fo) ? 2 : 0;
}
#endif
