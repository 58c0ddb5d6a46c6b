# The worked example of docs/deploy.md ("Putting the controller on a rig"): the C tick at 1 kHz
# against a simulated DAQ board, through the one file a lab writes, its driver (my_daq.c).
#   make -C examples/rig_driver            (after make codegen; or make example-driver from the top)
# What is compiled: the example's three files, the library's sources of generated/ (the tick,
# the generated model, the sensors; the list in generated/manifest.json "loop_sources") and the loop's
# POSIX ticker (birthsim_rt_posix.c), with the library's strict warnings (at -O2; the library itself is
# built at -O3, codegen/build.py).
GEN     ?= ../../generated
OUT     ?= ../../build/example
CC      ?= gcc
PYTHON  ?= python3
CFLAGS  ?= -std=c99 -O2 -Wall -Wextra -Werror -pedantic -Wno-unused-parameter -Wno-psabi
LIBSRC  := $(shell $(PYTHON) -c "import json; print(' '.join('$(GEN)/' + s for s in json.load(open('$(GEN)/manifest.json'))['loop_sources']))")
OWN     := main.c my_daq.c sim_board.c

$(OUT)/rig-driver-example: $(OWN) my_daq.h sim_board.h $(LIBSRC) $(GEN)/birthsim_rt_posix.c $(GEN)/birthsim_rt_io.h
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS) -I. -I$(GEN) -o $@ $(OWN) $(GEN)/birthsim_rt_posix.c $(LIBSRC) -lm

.PHONY: clean
clean:
	rm -f $(OUT)/rig-driver-example
