/*
 * The worked example's rig driver: the one file a lab writes to put the controller on its rig
 * (docs/deploy.md, "Putting the controller on a rig").  It implements birthsim_rt_io.h for a
 * DAQ board whose registers are memory-mapped (here the simulated board of sim_board.h; on a
 * real board, the same reads and writes go to the mmap()-ed registers or the vendor's calls).
 *
 *   read:  a new scan (the board's counter moved) -> tick_in by the BIRTHSIM_TICK_IN_* macros:
 *          pressure sensor volts, tracker pose (m) with its age (s) and counter, the scan's
 *          counter and times, an upper bound of its age, the board's status flags;
 *   write: the four valve set-points (V) to the DACs and the strobe, or the outputs disabled
 *          (the board then holds every valve at the safe state on its own);
 *   close: the outputs disabled.
 */
#include <string.h>

#include "my_daq.h"

static int daq_read(void *ctx, double now, double *in)
{
    my_daq *d = ctx;
    volatile sim_board_regs *r = d->regs;
    uint32_t scan = r->scan;
    int i;
    if (scan == d->last_scan)
        return 0;                    /* nothing new: in[NEW_SAMPLE] stays 0 */
    d->last_scan = scan;
    d->stats.rx++;
    in[BIRTHSIM_TICK_IN_NEW_SAMPLE] = 1;
    in[BIRTHSIM_TICK_IN_T_RX] = now;
    in[BIRTHSIM_TICK_IN_SEQ] = scan;
    in[BIRTHSIM_TICK_IN_T_RIG] = r->t_rig;
    for (i = 0; i < BIRTHSIM_TICK_IN_G_VOLTS_N; i++)
        in[BIRTHSIM_TICK_IN_G_VOLTS + i] = r->adc[i];
    in[BIRTHSIM_TICK_IN_G_POSE] = r->pose[0];
    in[BIRTHSIM_TICK_IN_G_POSE + 1] = r->pose[1];
    in[BIRTHSIM_TICK_IN_TRACKER_AGE] = r->tracker_age;
    in[BIRTHSIM_TICK_IN_TRACKER_SEQ] = (double)r->tracker_seq;
    in[BIRTHSIM_TICK_IN_AGE_BOUND] = now - r->t_scan;
    in[BIRTHSIM_TICK_IN_RIG_FLAGS] = r->status;
    return 0;
}

static int daq_write(void *ctx, double now, const double *U, int safe, uint32_t state)
{
    my_daq *d = ctx;
    volatile sim_board_regs *r = d->regs;
    int i;
    (void)now;
    (void)state;
    if (safe) {
        r->ctrl &= ~SIM_BOARD_OUT_ENABLE;
    } else {
        for (i = 0; i < 4; i++)
            r->dac[i] = U[i];
        r->ctrl |= SIM_BOARD_OUT_ENABLE;
    }
    r->strobe++;                     /* the board's watchdog sees the loop alive */
    d->stats.tx++;
    return 0;
}

static void daq_close(void *ctx)
{
    my_daq *d = ctx;
    d->regs->ctrl &= ~SIM_BOARD_OUT_ENABLE;
}

int my_daq_open(my_daq *d, sim_board_regs *regs, birthsim_rt_io *io)
{
    memset(d, 0, sizeof *d);
    d->regs = regs;
    regs->ctrl &= ~SIM_BOARD_OUT_ENABLE;
    io->name = "my_daq";
    io->ctx = d;
    io->read = daq_read;
    io->write = daq_write;
    io->close = daq_close;
    io->stats = &d->stats;
    return 0;
}
