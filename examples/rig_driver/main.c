/*
 * The worked example's loop (docs/deploy.md, "Putting the controller on a rig"): the C tick at
 * the loop rate against the simulated DAQ board, through the driver my_daq.c.  It is the
 * shape of birthsim-rt's loop without its supervisor (no command channel, no binary log, no
 * report): per tick, read (the driver) -> birthsim_tick -> write (the driver).
 *
 *   rig-driver-example SETUP DURATION LOG.csv [--realtime]
 *
 * SETUP: export_setup.py's file (float64 little-endian):
 *   [SETUP_VERSION, n_tick_cfg, n_sense, n_p, n_vmap, n_rig_sense, n_map_plant, n_state, rig_period,
 *    n_sub, plant_step, command_timeout, seed, n_force]
 *   tick_cfg, sense, p, vmap (the controller's valve map), rig_sense, map_plant, x0, force[n_force][2]
 * The first five are what the tick needs on any rig; the rest is the simulated board's world.
 * Without --realtime the loop's clock is virtual (tick k at k T, as fast as the machine runs);
 * with it, absolute deadlines on CLOCK_MONOTONIC (birthsim_rt_ticker of birthsim_rt_posix.c).
 * LOG.csv: one row per tick.  The summary goes to standard output.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "birthsim_rt_io.h"
#include "birthsim_rt_posix.h"
#include "birthsim_tick.h"
#include "my_daq.h"
#include "sim_board.h"

#define SETUP_VERSION 1.0
#define SETUP_HEAD 14
#define N_STATES 4                       /* WAIT RUN SAFE STOP: layout LOOP_STATES */
#define RT_PRIORITY 10                   /* SCHED_FIFO priority with --realtime (rt/config.py rt_priority's default) */

static void die(const char *msg)
{
    fprintf(stderr, "rig-driver-example: error: %s\n", msg);
    exit(2);
}

static double *take(FILE *f, long n, const char *what)
{
    double *v = calloc((size_t)(n > 0 ? n : 1), sizeof *v);
    char msg[160];
    if (v == NULL || fread(v, sizeof *v, (size_t)n, f) != (size_t)n) {
        snprintf(msg, sizeof msg, "setup: cannot read %s (%ld values)", what, n);
        die(msg);
    }
    return v;
}

static void expect(const char *what, double got, long want)
{
    char msg[200];
    if (got != (double)want) {
        snprintf(msg, sizeof msg, "setup: %s has %g values, this build's layout %ld (export again)", what, got, want);
        die(msg);
    }
}

int main(int argc, char **argv)
{
    double h[SETUP_HEAD], in[BIRTHSIM_TICK_IN_N], out[BIRTHSIM_TICK_OUT_N];
    double events[BIRTHSIM_TICK_EVENTS_MAX * BIRTHSIM_TICK_EVENT_N];
    double *tick_cfg, *sense, *p, *vmap, *rig_sense, *map_plant, *x0, *force, T, duration, t0 = 0.0, late;
    long long k, n_ticks, n_run = 0, state_ticks[N_STATES] = {0, 0, 0, 0};
    char notes[512];
    int64_t deadline;
    int realtime, i, state = 0;
    birthsim_tick_cfg cfg;
    birthsim_tick_state *st;
    birthsim_rt_ticker tk;
    birthsim_rt_io io;
    sim_board board;
    my_daq daq;
    FILE *f, *log;
    if (argc < 4 || argc > 5 || (argc == 5 && strcmp(argv[4], "--realtime") != 0)) {
        fprintf(stderr, "usage: %s SETUP DURATION LOG.csv [--realtime]\n", argv[0]);
        return 2;
    }
    realtime = argc == 5;
    duration = atof(argv[2]);
    if (!(duration > 0.0 && duration <= 3600.0))
        die("DURATION must be in (0, 3600] s");
    if ((f = fopen(argv[1], "rb")) == NULL)
        die("cannot open SETUP");
    if (fread(h, sizeof h[0], SETUP_HEAD, f) != SETUP_HEAD || h[0] != SETUP_VERSION)
        die("SETUP is not a setup of export_setup.py (or of another version)");
    expect("tick_cfg", h[1], BIRTHSIM_TICK_CFG_N);
    expect("sense", h[2], BIRTHSIM_SENSE_N);
    expect("p", h[3], BIRTHSIM_P_N);
    expect("rig_sense", h[5], BIRTHSIM_SENSE_N);
    expect("x0", h[7], BIRTHSIM_STATE_N);
    tick_cfg = take(f, BIRTHSIM_TICK_CFG_N, "tick_cfg");
    sense = take(f, BIRTHSIM_SENSE_N, "sense");
    p = take(f, BIRTHSIM_P_N, "p");
    vmap = take(f, (long)h[4], "the valve map");
    rig_sense = take(f, BIRTHSIM_SENSE_N, "rig_sense");
    map_plant = take(f, (long)h[6], "the plant's valve map");
    x0 = take(f, BIRTHSIM_STATE_N, "x0");
    force = take(f, 2 * (long)h[13], "the force table");
    fclose(f);

    /* the hardware (simulated) and the driver: on a rig, only my_daq_open() on the real registers */
    if (sim_board_init(&board, rig_sense, p, map_plant, x0, force, (long)h[13], h[8], (long)h[9], h[10], h[11],
                       tick_cfg[BIRTHSIM_TICK_CFG_U_SAFE], tick_cfg[BIRTHSIM_TICK_CFG_U_MIN],
                       tick_cfg[BIRTHSIM_TICK_CFG_U_MAX], (uint64_t)h[12]) != 0)
        die("the simulated board's sensors cannot be set up");
    my_daq_open(&daq, &board.regs, &io);

    /* the tick */
    cfg.loop = tick_cfg;
    cfg.sense = sense;
    cfg.p = p;
    cfg.valve_map = vmap;
    st = malloc((size_t)birthsim_tick_state_size());
    if (st == NULL || birthsim_tick_init(&cfg, st) != 0)
        die("birthsim_tick_init refused the configuration");
    T = tick_cfg[BIRTHSIM_TICK_CFG_PERIOD];
    n_ticks = (long long)floor(duration / T + 0.5);

    if ((log = fopen(argv[3], "w")) == NULL)
        die("cannot open LOG.csv");
    fputs("t,state,active,x_m,y_m,x_cd,y_cd,K_clx,K_cly,F_ex,F_ey,U_p1,U_n1,U_p2,U_n2,rig_flags\n", log);
    if (realtime) {
        birthsim_rt_setup(RT_PRIORITY, 1, notes, sizeof notes);     /* SCHED_FIFO and mlockall where permitted */
        printf("real-time setup: [%s]\n", notes);
        birthsim_rt_ticker_start(&tk, T, 0.0);
        t0 = birthsim_rt_now();
    }
    for (k = 0;; k++) {
        double now, t;
        if (realtime) {                           /* absolute deadlines; a stall skips them, k stays the tick's */
            k = birthsim_rt_ticker_next(&tk, &deadline, &late);
            now = birthsim_rt_now() - t0;
        }
        if (k >= n_ticks)
            break;
        t = (double)k * T;
        if (!realtime)
            now = t;
        sim_board_run(&board, now);               /* the hardware's time passes (not on a rig) */

        for (i = 0; i < BIRTHSIM_TICK_IN_N; i++)  /* 1. read */
            in[i] = NAN;
        in[BIRTHSIM_TICK_IN_K] = (double)k;
        in[BIRTHSIM_TICK_IN_T] = t;
        in[BIRTHSIM_TICK_IN_NOW] = now;
        in[BIRTHSIM_TICK_IN_NEW_SAMPLE] = 0;
        in[BIRTHSIM_TICK_IN_N_PKT_ERR] = 0;
        io.read(io.ctx, now, in);
        birthsim_tick(&cfg, st, in, NULL, out, events);   /* 2. the tick */
        io.write(io.ctx, now, out + BIRTHSIM_TICK_OUT_G_U, out[BIRTHSIM_TICK_OUT_RUN] == 0.0,  /* 3. write */
                 (uint32_t)out[BIRTHSIM_TICK_OUT_STATE]);

        n_run++;
        state = (int)out[BIRTHSIM_TICK_OUT_STATE];
        if (state >= 0 && state < N_STATES)
            state_ticks[state]++;
        fprintf(log, "%.6f,%d,%.0f,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.0f\n", t, state,
                out[BIRTHSIM_TICK_OUT_ACTIVE], board.regs.pose[0], board.regs.pose[1], out[BIRTHSIM_TICK_OUT_X_CD],
                out[BIRTHSIM_TICK_OUT_Y_CD], out[BIRTHSIM_TICK_OUT_SCHED_K_CLX], out[BIRTHSIM_TICK_OUT_SCHED_K_CLY],
                board.F[0], board.F[1], out[BIRTHSIM_TICK_OUT_G_U], out[BIRTHSIM_TICK_OUT_G_U + 1],
                out[BIRTHSIM_TICK_OUT_G_U + 2], out[BIRTHSIM_TICK_OUT_G_U + 3], (double)board.regs.status);
    }
    /* the end: state STOP, the safe state, the driver closed */
    birthsim_tick_stop(st);
    for (i = 0; i < 4; i++)
        out[BIRTHSIM_TICK_OUT_G_U + i] = tick_cfg[BIRTHSIM_TICK_CFG_U_SAFE];
    io.write(io.ctx, 0.0, out + BIRTHSIM_TICK_OUT_G_U, 1, N_STATES - 1);
    io.close(io.ctx);
    fclose(log);
    printf("rig-driver-example: driver %s, %lld ticks at %g Hz (%s clock), samples read %lld, set-points written %lld\n",
           io.name, n_run, 1.0 / T, realtime ? "real-time" : "virtual", io.stats->rx, io.stats->tx);
    printf("ticks by state: wait %lld, run %lld, safe %lld, stop %lld; last state %d; board flags 0x%x\n",
           state_ticks[0], state_ticks[1], state_ticks[2], state_ticks[3], state, (unsigned)board.regs.status);
    if (realtime)
        printf("overruns %lld, missed deadlines %lld\n", tk.overruns, tk.missed);
    return 0;
}
