# Quick start: `make demo`, `make test`. Needs only Python 3.11+ and make.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO   := demo_out

.PHONY: demo test bench lock clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# The exact versions of constraints.txt (the ones the suite passed with), within
# the ranges of pyproject.toml; either file changing reinstalls.
$(STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/jaxupdate example garteur $(DEMO)
	$(BIN)/jaxupdate correlate $(DEMO)/garteur_model.toml $(DEMO)/garteur_measured.json --json $(DEMO)/correlation.json
	$(BIN)/jaxupdate update $(DEMO)/garteur_model.toml $(DEMO)/garteur_measured.json --params A,EI \
		--out $(DEMO)/garteur_updated.toml --report $(DEMO)/report --json $(DEMO)/update.json
	@echo "report: $(DEMO)/report/index.html (updated model: $(DEMO)/garteur_updated.toml)"

# One pytest worker per core (pytest-xdist), each test file on one worker: its
# module fixtures (and their JAX compiles) are built once. The 25 slowest tests are listed at the end.
test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n auto --dist loadfile --durations=25

bench: $(STAMP)
	$(BIN)/python benchmarks/sensitivity.py

# Refresh constraints.txt from the ranges (fresh venv, install, freeze); rerun
# after adding a dependency, then `make test` installs and tests the new set.
lock:
	PYTHON=$(PYTHON) tools/lock.sh

clean:
	rm -rf $(DEMO) .pytest_cache
