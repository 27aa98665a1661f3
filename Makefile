# Qolo testbed: the two commands of the README, each bootstrapping what it needs.
#   make demo   create .venv if missing, install, run the demo scenario (metrics, rerun recording, video)
#   make test   same bootstrap, then the import contract and the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed
PYTEST_ARGS ?=

export MUJOCO_GL ?= egl

.PHONY: demo test bench install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/qolo demo

test: $(STAMP)
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -n 2 -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/qolo bench

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis build *.egg-info
