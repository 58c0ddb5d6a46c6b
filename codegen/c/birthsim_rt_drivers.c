/*
 * The rig I/O drivers compiled into birthsim-rt (hand-written; copied into generated/ by codegen;
 * compiled into birthsim-rt only, by `make rt`), chosen at start-up by `--driver NAME`
 * (`python -m birthsim.loop --engine c --driver NAME`); birthsim_rt_io.h is their interface.
 *
 *   udp          the UDP v2 link (birthsim_rt_udp.c) on the session's socket (--udp-fd): the rig of
 *                `python -m birthsim.rig`, or an I/O board that speaks protocol v2;
 *   example-daq  the worked example's DAQ driver (examples/rig_driver/my_daq.c) on its simulated
 *                board (sim_board.c), the board's world from export_setup.py's file (--driver-arg).
 *
 * A lab's own driver is one more line here and its C file in codegen/build.py's DRIVER_SOURCES.
 */
#include "birthsim_rt_io.h"
#include "birthsim_rt_udp.h"

int rig_example_daq_open(const birthsim_rt_driver_args *a, birthsim_rt_io *io, char *err, size_t n_err);

const birthsim_rt_driver birthsim_rt_drivers[] = {
    {"udp", "the UDP v2 link on the session's socket (--udp-fd): python -m birthsim.rig, or a board speaking "
            "protocol v2", birthsim_rt_udp_driver_open},
    {"example-daq", "examples/rig_driver/my_daq.c on its simulated DAQ board; --driver-arg: the file of "
                    "examples/rig_driver/export_setup.py", rig_example_daq_open},
};
const int birthsim_rt_n_drivers = (int)(sizeof birthsim_rt_drivers / sizeof birthsim_rt_drivers[0]);
