# birthsim: every target sets itself up (virtual environment, install, codegen); all are idempotent, and
# rebuild nothing when nothing changed: a second `make run` neither regenerates nor recompiles nor reruns.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Code generation is up to date when build/codegen.stamp is newer than everything the generated C depends on
# (the inputs of birthsim_codegen.provenance.content_hash: models, generator, C sources; the installed tools;
# the generated files themselves, so that a hand edit is undone) and the library it names exists.
CODEGEN    := build/codegen.stamp
GEN_INPUTS := $(wildcard models/*.py codegen/*.py codegen/c/*) $(wildcard generated/*)
ifeq ($(wildcard $(shell cat $(CODEGEN) 2>/dev/null)),)
.PHONY: $(CODEGEN)
endif
# The paper's job is up to date when its outputs are newer than the library, the runtime's sources, the
# scenarios and the default valve map (rm runs/paper/.done to run it again regardless)
RUN_DONE   := runs/paper/.done
RUN_INPUTS := $(wildcard src/birthsim/*.py src/birthsim/*/*.py scenarios/*.toml data/valve/*)
# The FMUs are up to date when they are newer than the library (and so the tables it was generated from),
# their generator and C, and the default valve map they carry (docs/fmu.md)
FMU_DONE   := build/fmu/.done
FMU_INPUTS := $(wildcard codegen/fmu/*) codegen/valve_map.py data/valve/mpye5_m5_010b_synthetic.csv

.PHONY: setup codegen codegen-check valve-map test lint run verify bench sweep robustness mcu fmu clean help rt bench-rt example-driver bench-robots

help:
	@echo "make run       set up, generate, compile, simulate the paper's scenarios (tables, figures in runs/)"
	@echo "make test      set up, generate, compile, lint (ruff), run the test suite"
	@echo "make lint      ruff over the whole tree (zero findings required)"
	@echo "make codegen   emit C into generated/ and compile build/lib/libbirthsim_<hash>.so and build/bin/ (make rt)"
	@echo "make rt        compile the real-time loop build/bin/birthsim-rt and build/bin/birthsim-timer-floor"
	@echo "make bench-rt  C and Python loops, each controller, 60 s each against the simulated rig, each beside the timer floor of its own window; stiffness against the virtual clock (10 min)"
	@echo "make verify    audit the paper's printed equations (runs/verify/report.md)"
	@echo "make bench     benchmarks (results in bench/results.json and bench/results.txt)"
	@echo "make sweep     300-run Monte Carlo of the disturbance scenario (runs/sweeps/monte_carlo/)"
	@echo "make robustness  360-run plant-mismatch x friction x sensing study (runs/sweeps/robustness/)"
	@echo "make example-driver  build and run the rig-driver example: the tick at 1 kHz on a simulated DAQ board (docs/deploy.md)"
	@echo "make mcu       cross-build the control path for Cortex-M7/M4F, float64/float32, replay on QEMU (build/mcu/)"
	@echo "make fmu       FMI 2.0 co-simulation FMUs of the plant and the controller (build/fmu/, docs/fmu.md)"
	@echo "make valve-map re-synthesize the default servovalve map file (maps are run-time data: docs/valve_maps.md)"

# Each step longer than a few seconds says what it does and how long it usually takes (README, "How long")
$(STAMP): pyproject.toml
	@echo "setup: a virtual environment in $(VENV), then pip installs the pinned dependencies (once: about 3 min)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e ".[symbolic,distributed,test]"
	touch $(STAMP)

setup: $(STAMP)

$(CODEGEN): $(STAMP) $(GEN_INPUTS)
	@echo "codegen: emitting the C of models/ into generated/ (about 10 s), then compiling the library (about 2-2.5 min; redone only when a model, the generator or a C source changes)"
	$(PY) -m birthsim_codegen
	@mkdir -p $(@D)
	$(PY) -c "import birthsim; print(birthsim.load().path)" > $@.tmp && mv $@.tmp $@

codegen: $(CODEGEN) rt

codegen-check: $(STAMP)
	$(PY) -m birthsim_codegen --check

valve-map: $(STAMP)
	$(PY) -m birthsim_codegen.valve_map

test: $(CODEGEN) rt lint
	@echo "test: the test suite (set-up done; pytest prints a dot per test)"
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check .

$(RUN_DONE): $(CODEGEN) $(RUN_INPUTS)
	@echo "run: simulating the paper's scenarios with every controller, then the tables and figures (about 40 s)"
	$(PY) -m birthsim.run --generated
	touch $@

run: $(RUN_DONE)

$(FMU_DONE): $(CODEGEN) $(FMU_INPUTS)
	$(PY) -m birthsim_codegen.fmu build --out $(@D)
	touch $@

fmu: $(FMU_DONE)

verify: $(CODEGEN)
	$(PY) -m birthsim.verify --out runs/verify

bench: $(CODEGEN)
	$(PY) -m birthsim.bench

sweep: $(CODEGEN)
	$(PY) -m birthsim.sweep sweeps/monte_carlo.toml

robustness: $(CODEGEN)
	$(PY) -m birthsim.sweep sweeps/robustness.toml

# --- the real-time loop in C (docs/deploy.md): programs of generated/, statically linked with its library sources
RT_PROGRAMS := build/bin/birthsim-rt build/bin/birthsim-timer-floor

build/bin/%: $(CODEGEN)
	@echo "rt: compiling $@ (birthsim-rt about 45 s, birthsim-timer-floor 3 s)"
	$(PY) -m birthsim_codegen.build $* $@

# birthsim-rt's driver example-daq: the worked example's driver and board (codegen/build.py DRIVER_SOURCES)
build/bin/birthsim-rt: $(wildcard examples/rig_driver/*.c examples/rig_driver/*.h)

rt: $(RT_PROGRAMS)

# BENCH_RT: options of benchmarks/rt_loop.py, e.g. make bench-rt BENCH_RT="--duration 10" for a development run
bench-rt: $(CODEGEN) rt
	$(PY) benchmarks/rt_loop.py $(BENCH_RT)

# How cost grows with the number of cylinders (issue 24): plant step build, C generation, gcc -O2, ns per step
bench-robots: $(STAMP)
	$(PY) benchmarks/robot_scaling.py

# The worked example of docs/deploy.md: a rig driver and the tick against a simulated DAQ board (build/example/)
example-driver: $(CODEGEN)
	$(MAKE) -s -C examples/rig_driver PYTHON=$(abspath $(PY))
	$(PY) examples/rig_driver/export_setup.py build/example/setup.bin --set K_clx=1500 --set K_cly=2500 \
	    --forces plateaus:F=50,period=4,n=1,start=2 --duration 6.5
	build/example/rig-driver-example build/example/setup.bin 6.5 build/example/log.csv
	$(PY) examples/rig_driver/analyse.py build/example/log.csv

# Microcontroller firmware (arm-none-eabi-gcc; qemu-system-arm for the replay): docs/deploy.md, Microcontroller
mcu: $(CODEGEN)
	$(PY) -m birthsim.mcu --run

clean:
	rm -rf build runs $(VENV)
