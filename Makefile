# Two commands from a fresh clone (Python >= 3.11 and pip): `make demo`, `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: demo test lint bench slow mutate planted clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[plot,cli,mujoco,mjx,dev,sweep]"
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/vimpc demo

# The suite in parallel processes, one per core and at most 4 (pytest-xdist).
test: $(VENV)/.installed
	$(PY) -m pytest -q --numprocesses=auto --maxprocesses=4 --durations=25

slow: $(VENV)/.installed
	$(PY) -m pytest -q -m slow

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check src tests benchmarks examples tools

# Mutation testing of the update-rule code (docs/testing.md): by default the tenth of
# the mutants whose number ends in 0; FULL=1 runs all of them.
MUTANTS := $(if $(FULL),,'*0')
# Every mutant's tests compile again in a fresh process; the programs a mutant does not
# change come from a persistent compilation cache that the clean run fills (about half
# of a test file's time on this CPU).
MUTATE_CACHE := JAX_COMPILATION_CACHE_DIR=$(CURDIR)/mutants/jax-cache \
	JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0 JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES=-1
mutate: $(VENV)/.installed
	mkdir -p mutants/src  # on sys.path from the start, or Python caches it as missing
	PYTHONPATH=$(CURDIR)/mutants/src $(MUTATE_CACHE) $(VENV)/bin/mutmut run --max-children $(or $(JOBS),2) $(MUTANTS)
	mkdir -p runs && $(PY) tools/mutation_report.py $(if $(FULL),,--sample) --json runs/mutation.json

# Known bugs planted one at a time; each must fail a default-suite test.
planted: $(VENV)/.installed
	$(PY) tools/planted_bugs.py

bench: $(VENV)/.installed
	$(VENV)/bin/vimpc bench --json

clean:
	rm -rf $(VENV) runs .pytest_cache mutants
