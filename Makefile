# birthsim: every target sets itself up (virtual environment, install, codegen); all are idempotent.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup codegen codegen-check valve-map test lint run verify bench sweep robustness clean help

help:
	@echo "make run       set up, generate, compile, simulate the paper's scenarios (tables, figures in runs/)"
	@echo "make test      set up, generate, compile, lint (ruff), run the test suite"
	@echo "make lint      ruff over the whole tree (zero findings required)"
	@echo "make codegen   emit C into generated/ and compile build/lib/libbirthsim_<hash>.so"
	@echo "make verify    audit the paper's printed equations (runs/verify/report.md)"
	@echo "make bench     benchmarks (results in bench/results.json and bench/results.txt)"
	@echo "make sweep     300-run Monte Carlo of the disturbance scenario (runs/sweeps/monte_carlo/)"
	@echo "make robustness  360-run plant-mismatch x friction x sensing study (runs/sweeps/robustness/)"
	@echo "make valve-map re-synthesize the default servovalve map file (maps are run-time data: docs/valve_maps.md)"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e ".[symbolic,distributed,test]"
	touch $(STAMP)

setup: $(STAMP)

codegen: $(STAMP)
	$(PY) -m birthsim_codegen

codegen-check: $(STAMP)
	$(PY) -m birthsim_codegen --check

valve-map: $(STAMP)
	$(PY) -m birthsim_codegen.valve_map

test: codegen lint
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check .

run: codegen
	$(PY) -m birthsim.run --generated

verify: codegen
	$(PY) -m birthsim.verify --out runs/verify

bench: codegen
	$(PY) -m birthsim.bench

sweep: codegen
	$(PY) -m birthsim.sweep sweeps/monte_carlo.toml

robustness: codegen
	$(PY) -m birthsim.sweep sweeps/robustness.toml

clean:
	rm -rf build runs $(VENV)
