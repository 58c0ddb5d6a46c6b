/*
 * birthsim real-time loop: the rig I/O driver interface (hand-written; copied into generated/ by
 * codegen).  The loop (birthsim-rt, birthsim_rt_main.c) talks to the rig only through one
 * birthsim_rt_io: what a lab writes to put the controller on its own I/O (a DAQ board, a fieldbus)
 * is one driver, a C file that fills this struct, and nothing else.  The UDP v2 link to
 * `python -m birthsim.rig` (birthsim_rt_udp.c) is one driver; examples/rig_driver/ is another,
 * a memory-mapped DAQ board backed by the simulated rig in-process.  The Python twin of this
 * interface is src/birthsim/rt/rig_io.py RigInterface.
 *
 * Units and positions are those of the tick's layouts (generated/birthsim_sizes.h, from
 * models/layout.py): a driver writes tick_in only through the BIRTHSIM_TICK_IN_* macros.
 *
 * Per tick the loop calls, in this order:
 *   read(ctx, now, in)   before the tick.  The loop has set every entry of in[] to NaN, except
 *                        in[NOW] = now (s, CLOCK_MONOTONIC), in[NEW_SAMPLE] = 0, in[N_PKT_ERR] = 0.
 *                        The driver never waits.  If a sample newer than the last one read is
 *                        there, it sets in[NEW_SAMPLE] = 1 and fills
 *                          in[T_RX]          s, loop clock at the sample's receipt (now)
 *                          in[SEQ]           the sample's counter (strictly increasing)
 *                          in[T_RIG]         s, the rig's clock at the sample
 *                          in[G_VOLTS + i]   V, the four pressure sensors' outputs, in the valve
 *                                            order V_p1 V_n1 V_p2 V_n2 (raw volts: the tick tares
 *                                            and converts them with tick_cfg p_v_zero, p_v_span)
 *                          in[G_POSE + 0, 1] m, the tracker's end-effector pose x_m, y_m
 *                          in[TRACKER_AGE]   s, the age of that pose at T_RIG
 *                          in[TRACKER_SEQ]   the tracker's own sample counter
 *                          in[AGE_BOUND]     s, an upper bound of the sample's age on the loop's
 *                                            clock (NaN: unknown; the tick's packet_age_max)
 *                          in[RIG_FLAGS]     the rig's flags (BIRTHSIM_RT_RIG_* of
 *                                            birthsim_rt_proto.h: safe, interlock, ...; 0: none)
 *                        A malformed sample is not used: in[N_PKT_ERR] counts them (packet fault).
 *                        Returns 0, or -1 on an I/O error (counted; the tick's sensor_timeout acts).
 *   write(ctx, now, U, safe, state)   after the tick: the four valve set-points U (V, the order of
 *                        tick_out U_p1 U_n1 U_p2 U_n2) when safe == 0; when safe != 0 the valves go
 *                        to the safe state (U holds tick_cfg u_safe four times).  state: the loop's
 *                        state code (LOOP_STATES: 0 WAIT, 1 RUN, 2 SAFE, 3 STOP).  Never waits.
 *   close(ctx)           once, after the last write (the safe state, three times).
 *
 * What a driver must guarantee (docs/deploy.md, "The safety contract"): the valves reach the safe
 * state (tick_cfg u_safe, 5 V: every valve closed) on their own, in hardware or in the board's
 * firmware, when the loop stops writing for longer than the rig's command timeout, and at power-up
 * before the first write; the rig's interlocks (pressure, stroke) act on the board, not in the loop.
 */
#ifndef BIRTHSIM_RT_IO_H
#define BIRTHSIM_RT_IO_H

#include <stddef.h>
#include <stdint.h>

#include "birthsim_rt_proto.h"
#include "birthsim_sizes.h"

/* What the driver counts (the loop's report and status; a driver without a network leaves most 0). */
typedef struct {
    long long rx;                              /* samples (datagrams, scans) received */
    long long tx;                              /* set-points sent */
    long long dropped[3];                      /* not the rig's, dropped without a fault: peer, auth, replay */
    long long pkt[BIRTHSIM_RT_N_ERRORS];       /* malformed samples by kind (BIRTHSIM_RT_E_* codes) */
    long long socket_errors;                   /* I/O errors */
    double pkt_last[4];                        /* the first malformed sample of the last tick with one:
                                                  code, bytes, version byte, seq (NaN where unknown) */
} birthsim_rt_io_stats;

typedef struct {
    const char *name;                          /* the driver's name, in the report */
    void *ctx;                                 /* the driver's own state */
    int (*read)(void *ctx, double now, double *in);
    int (*write)(void *ctx, double now, const double *U, int safe, uint32_t state);
    void (*close)(void *ctx);
    birthsim_rt_io_stats *stats;               /* owned by the driver, read by the loop */
} birthsim_rt_io;

/* The drivers compiled into birthsim-rt (birthsim_rt_drivers.c), one chosen at start-up by
 * `birthsim-rt --driver NAME [--driver-arg TEXT]` (python -m birthsim.loop --engine c --driver NAME).
 * What a driver's open gets: */
typedef struct {
    int udp_fd;                                /* --udp-fd: the session's connected UDP socket (-1: none) */
    const uint8_t *key;                        /* the session key, BIRTHSIM_RT_KEY bytes (the setup's) */
    const char *arg;                           /* --driver-arg: the driver's own argument (NULL: none) */
    const double *tick_cfg;                    /* the tick's settings (tick_cfg: period, u_safe, u_min, u_max) */
} birthsim_rt_driver_args;

typedef struct {
    const char *name;                          /* --driver NAME */
    const char *about;                         /* one line: what it drives, what --driver-arg is */
    /* Open the driver and fill io; 0, or -1 with a one-line reason in err (no newline). */
    int (*open)(const birthsim_rt_driver_args *a, birthsim_rt_io *io, char *err, size_t n_err);
} birthsim_rt_driver;

extern const birthsim_rt_driver birthsim_rt_drivers[];     /* the first is the default */
extern const int birthsim_rt_n_drivers;

#endif
