/* The worked example's rig driver (birthsim_rt_io.h) for the DAQ board of sim_board.h. */
#ifndef MY_DAQ_H
#define MY_DAQ_H

#include "birthsim_rt_io.h"
#include "sim_board.h"

typedef struct {
    sim_board_regs *regs;            /* the board's registers (on a real board: mmap() of its BAR) */
    uint32_t last_scan;              /* the newest scan read */
    birthsim_rt_io_stats stats;
} my_daq;

/* Open the driver on the board's registers, outputs disabled (the safe state); fills io. */
int my_daq_open(my_daq *d, sim_board_regs *regs, birthsim_rt_io *io);

#endif
