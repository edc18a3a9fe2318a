# One-command set-up: every target creates .venv and installs what it needs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
DEMO_OUT ?= demo-output

.PHONY: demo test test-slow bench bench-batch bench-load bench-jsbsim bench-attas clean help

help:
	@echo "make demo       create .venv, install ebm, simulate the default Schweizer 2-32 campaign and run EBM on it into $(DEMO_OUT)/"
	@echo "make test       create .venv, install ebm with test extras, run the default test suite"
	@echo "make test-slow  the slow tests only (marked 'slow')"
	@echo "make bench      the estimation benchmark against a filterpy baseline and a 1-hour log (one core, ~15 min); writes benchmarks/estimation.json"
	@echo "make bench-batch  batch estimation throughput with 1, 2 and 4 workers (processes and Dask); writes benchmarks/batch.json"
	@echo "make bench-load   200 uploads and 2,000 coefficient queries at concurrency 16 against its own ebm serve (~1 min); writes benchmarks/load.json"
	@echo "make bench-jsbsim accuracy against an independent truth: ebm on a JSBSim SGS 2-33 campaign (into benchmarks/out/jsbsim/) scored against JSBSim's aerodynamics (~1 min); writes benchmarks/jsbsim_accuracy.json"
	@echo "make bench-attas  ebm on the DLR ATTAS flight data of Jategaonkar's book against the book's estimates (needs EBM_ATTAS_DATA=BOOK/flt_data; ~5 min); writes benchmarks/attas_accuracy.json"
	@echo "make bench-noise  what the noise estimation adds to ebm estimate per maneuver (default campaign; ATTAS too with EBM_ATTAS_DATA); writes benchmarks/noise.json"
	@echo "make clean      remove .venv and generated output"

$(VENV)/.python-ok:
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "ebm needs Python >= 3.11, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	@touch $@

$(VENV)/.installed: pyproject.toml $(VENV)/.python-ok
	$(PY) -m pip install --quiet -e .
	@touch $@

$(VENV)/.installed-test: pyproject.toml $(VENV)/.python-ok
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/ebm demo --out $(DEMO_OUT) --force

test: $(VENV)/.installed-test
	$(PY) -m pytest

test-slow: $(VENV)/.installed-test
	$(PY) -m pytest -m slow

bench: $(VENV)/.installed-test
	$(PY) benchmarks/bench_estimation.py --hour --json benchmarks/estimation.json

bench-batch: $(VENV)/.installed-test
	$(PY) benchmarks/bench_batch.py --json benchmarks/batch.json

bench-load: $(VENV)/.installed-test
	$(PY) benchmarks/load.py --json benchmarks/load.json

bench-jsbsim: $(VENV)/.installed-test
	$(PY) benchmarks/jsbsim_accuracy.py --out benchmarks/out/jsbsim --json benchmarks/jsbsim_accuracy.json

bench-noise: $(VENV)/.installed-test
	$(PY) benchmarks/bench_noise.py --json benchmarks/noise.json

bench-attas: $(VENV)/.installed-test
	$(PY) benchmarks/attas_accuracy.py --out benchmarks/out/attas --every-rule --json benchmarks/attas_accuracy.json

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache
