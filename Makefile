# Two commands from a fresh clone (Python >= 3.11 and pip): `make demo`, `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: demo test lint bench slow clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[plot,mujoco,dev]"
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/vimpc demo

test: $(VENV)/.installed
	$(PY) -m pytest -q

slow: $(VENV)/.installed
	$(PY) -m pytest -q -m slow

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check src tests benchmarks examples

bench: $(VENV)/.installed
	$(VENV)/bin/vimpc bench --json

clean:
	rm -rf $(VENV) runs .pytest_cache
