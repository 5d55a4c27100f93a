# cosim: two commands on a fresh machine: `make run`, then `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
FMU_DIR := build/fmus
FMUS    := $(FMU_DIR)/Road.fmu $(FMU_DIR)/QuarterTruck.fmu $(FMU_DIR)/ControllableDamper.fmu \
           $(FMU_DIR)/PassiveDamper.fmu $(FMU_DIR)/Controller.fmu $(FMU_DIR)/WhiteboxDamper.fmu $(FMU_DIR)/Rig.fmu
FMU_SRC := $(wildcard fmus/*.py) $(wildcard models/*.py) $(wildcard models/data/*) $(wildcard fmus/loader/*.c)
DEFAULT_SCENARIO := scenarios/stochastic_first_order.yaml

.PHONY: all env fmus run test bench bench-full report clean

all: run

env: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

fmus: $(FMUS)

$(FMUS) &: $(STAMP) $(FMU_SRC)
	$(BIN)/python fmus/build.py --dest $(FMU_DIR)

run: fmus
	$(BIN)/cosim run $(DEFAULT_SCENARIO) --out results/default --plots

# two workers (pytest-xdist) with one BLAS thread each: two threads per worker on 2 cores made the suite
# slower than one process (OpenBLAS threads spin); the CLI sets the same default (cosim.cli)
test: fmus
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n 2

# make bench: the quick section (a few minutes: `cosim run` of the default scenario at 1 ms as fresh processes
# beside the bare FMI floor); make bench-full: every section (hours: the diagnose scoring). Both write
# $(OUT), results/bench.json by default; `make bench-full OUT=bench/results.json` updates the tracked file.
OUT ?= results/bench.json
bench: fmus
	$(BIN)/python bench/run.py --only whole_process --out $(OUT)

bench-full: fmus
	$(BIN)/python bench/run.py --all --out $(OUT)

.PHONY: reliability
reliability: fmus   # bad inputs and faults through the CLI -> $(OUT) "reliability" (make reliability OUT=bench/results.json)
	$(BIN)/python bench/reliability.py --out $(OUT)

report: fmus
	$(BIN)/cosim report study --out results/report

clean:
	rm -rf build results .pytest_cache
