/*
 * The worked example's driver as one of birthsim-rt's compiled-in drivers (`--driver example-daq`,
 * codegen/c/birthsim_rt_drivers.c): my_daq.c, unchanged, on the simulated board of sim_board.c.
 * It is NOT what a user writes (that is my_daq.c alone): on a rig, the open maps the board's
 * registers and the read is my_daq's read; here the open builds the simulated board from
 * export_setup.py's file (--driver-arg) and the read first lets the board's time pass up to `now`
 * (sim_board_run), as main.c does before each tick.
 *
 * Of the file, the board takes its world: the plant's parameters (the file's p), the rig's sensors,
 * the plant's valve map, the initial state, the force table and the rig's settings (rate, plant
 * step, command timeout, seed).  The tick's part of the file (tick_cfg, sense, the controller's
 * valve map) is skipped: birthsim-rt's tick is set up by its supervisor.  The valve limits
 * (u_safe, u_min, u_max) are those of the running tick.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "birthsim_rt_io.h"
#include "my_daq.h"
#include "sim_board.h"

#define SETUP_VERSION 1.0          /* main.c, export_setup.py */
#define SETUP_HEAD 14
#define SETUP_MAX_BYTES (64L << 20)   /* 64 MB: an hour's force table at 1 kHz is 58 MB */

int rig_example_daq_open(const birthsim_rt_driver_args *a, birthsim_rt_io *io, char *err, size_t n_err);

static struct {
    sim_board board;
    my_daq daq;
    int (*daq_read)(void *, double, double *);
} ex;

static int board_read(void *ctx, double now, double *in)
{
    sim_board_run(&ex.board, now);             /* the hardware's time passes (not on a rig) */
    return ex.daq_read(ctx, now, in);
}

static double *take(FILE *f, double n)
{
    double *v = calloc((size_t)(n > 0 ? n : 1), sizeof *v);
    if (v != NULL && fread(v, sizeof *v, (size_t)n, f) != (size_t)n) {
        free(v);
        v = NULL;
    }
    return v;
}

int rig_example_daq_open(const birthsim_rt_driver_args *a, birthsim_rt_io *io, char *err, size_t n_err)
{
    double h[SETUP_HEAD], *skip, *p, *rig_sense, *map_plant, *x0, *force;
    struct stat sb;
    FILE *f;
    if (a->arg == NULL) {
        snprintf(err, n_err, "--driver example-daq needs --driver-arg FILE (examples/rig_driver/export_setup.py's)");
        return -1;
    }
    if (stat(a->arg, &sb) != 0 || !S_ISREG(sb.st_mode) || sb.st_size > SETUP_MAX_BYTES) {
        snprintf(err, n_err, "--driver-arg %s: not a regular file of at most %ld bytes", a->arg, SETUP_MAX_BYTES);
        return -1;
    }
    if ((f = fopen(a->arg, "rb")) == NULL || fread(h, sizeof h[0], SETUP_HEAD, f) != SETUP_HEAD ||
        h[0] != SETUP_VERSION || h[1] != BIRTHSIM_TICK_CFG_N || h[2] != BIRTHSIM_SENSE_N || h[3] != BIRTHSIM_P_N ||
        h[5] != BIRTHSIM_SENSE_N || h[7] != BIRTHSIM_STATE_N || !(h[4] >= 1 && h[4] < 1e7) ||
        !(h[6] >= 1 && h[6] < 1e7) || !(h[13] >= 0 && h[13] <= 8e6) || !(h[8] > 0 && h[8] < 1) ||
        !(h[9] >= 1 && h[9] <= 1000) || !(h[10] > 0) || !(h[11] > 0)) {
        if (f != NULL)
            fclose(f);
        snprintf(err, n_err, "--driver-arg %s: not a setup of export_setup.py for this build (export it again)", a->arg);
        return -1;
    }
    skip = take(f, h[1] + h[2]);               /* the tick's part: its supervisor's */
    p = take(f, h[3]);
    free(take(f, h[4]));
    rig_sense = take(f, h[5]);
    map_plant = take(f, h[6]);
    x0 = take(f, h[7]);
    force = take(f, 2 * h[13]);
    fclose(f);
    free(skip);
    if (p == NULL || rig_sense == NULL || map_plant == NULL || x0 == NULL || force == NULL) {
        snprintf(err, n_err, "--driver-arg %s: shorter than its header says (export it again)", a->arg);
        return -1;
    }
    if (sim_board_init(&ex.board, rig_sense, p, map_plant, x0, force, (long)h[13], h[8], (long)h[9], h[10], h[11],
                       a->tick_cfg[BIRTHSIM_TICK_CFG_U_SAFE], a->tick_cfg[BIRTHSIM_TICK_CFG_U_MIN],
                       a->tick_cfg[BIRTHSIM_TICK_CFG_U_MAX], (uint64_t)h[12]) != 0) {
        snprintf(err, n_err, "--driver-arg %s: the simulated board's sensors cannot be set up", a->arg);
        return -1;
    }
    free(x0);                                  /* copied by the board; the rest it keeps */
    my_daq_open(&ex.daq, &ex.board.regs, io);
    ex.daq_read = io->read;
    io->read = board_read;
    return 0;
}
