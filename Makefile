# Qolo testbed: the two commands of the README, each bootstrapping what it needs from the lock.
#   make demo         create .venv if missing, install the locked set, run the demo scenario
#   make test         same bootstrap, then the checks (ruff lint and format, mypy on pipeline/ and
#                     sim/) and the test suite (which checks the import contract of
#                     pyproject.toml [tool.importlinter] with lint-imports)
#   make check        the lint, format and type checks alone; make fmt formats pipeline/ and sim/
#   make lock         re-resolve requirements.lock after a change to pyproject.toml (pins kept;
#                     UPGRADE=1 moves every package to the newest version the ranges allow)
#   make test-latest  the suite against the newest resolvable versions, in .venv-latest (canary)
#   make docs-images  the README's demo pictures in docs/ from the deterministic demo
#                     (BASELINES=runs/sweeps/baselines: also the baselines sweep's summary figure)
#   make docs         the manual (docs/, mkdocs.yml) built into site/, failing on any broken link
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
UV      = $(BIN)/uv
LOCK    = requirements.lock
STAMP   = $(VENV)/.installed
PYTEST_ARGS ?=
UPGRADE ?=
LATEST  = .venv-latest
# mediapy.read_video finds the locked imageio-ffmpeg's ffmpeg (experiments/media.py expose_ffmpeg)
FFMPEG  = $(VENV)/.ffmpeg
EXPOSE  = -c 'from experiments.media import expose_ffmpeg; expose_ffmpeg()'

export MUJOCO_GL ?= egl

# The uv version pinned in the lock (uv installs the rest).
UV_PIN = $(shell sed -n 's/^uv==\([^ ]*\).*/\1/p' $(LOCK))
COMPILE = pip compile pyproject.toml --extra dev --universal --python-version 3.11 \
          --generate-hashes --no-emit-package qolo-testbed --custom-compile-command "make lock"

.PHONY: demo test check fmt bench install lock test-latest clean docs-images docs

$(BIN)/python:
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required (set PYTHON=...)")'
	$(PYTHON) -m venv $(VENV)

$(UV): | $(BIN)/python
	$(BIN)/python -m pip install --quiet --disable-pip-version-check "uv==$(UV_PIN)"

# Exactly the locked set (hash-checked; anything else in the venv is removed), then this
# checkout in editable mode, built with the locked setuptools.
$(STAMP): $(LOCK) pyproject.toml | $(UV)
	$(UV) pip sync --quiet --python $(BIN)/python --require-hashes $(LOCK)
	$(UV) pip install --quiet --python $(BIN)/python --no-deps --no-build-isolation -e .
	touch $(STAMP)

$(FFMPEG): $(STAMP)
	$(BIN)/python $(EXPOSE)
	touch $(FFMPEG)

install: $(STAMP) $(FFMPEG)

demo: $(STAMP) $(FFMPEG)
	$(BIN)/qolo demo

# Lint, format and type checks of pipeline/ and sim/ (configured in pyproject.toml).
CHECKED = pipeline sim crowd_models

check: $(STAMP) $(FFMPEG)
	$(BIN)/ruff check $(CHECKED)
	$(BIN)/ruff format --check $(CHECKED)
	$(BIN)/mypy

fmt: $(STAMP)
	$(BIN)/ruff check --fix $(CHECKED)
	$(BIN)/ruff format $(CHECKED)

test: check
	$(BIN)/python -m pytest -n 2 -q $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/qolo bench

# BASELINES=runs/sweeps/baselines also redraws docs/baselines_summary.png from that finished sweep
BASELINES ?=
docs-images: $(STAMP) $(FFMPEG)
	$(BIN)/python -m experiments.docs_images $(if $(BASELINES),--baselines $(BASELINES))

docs: $(STAMP)
	$(BIN)/mkdocs build --strict -d site

lock: | $(UV)
	$(UV) $(COMPILE) $(if $(UPGRADE),--upgrade) -o $(LOCK)

test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install --quiet --disable-pip-version-check uv
	$(LATEST)/bin/uv pip install --quiet --python $(LATEST)/bin/python --upgrade -e ".[dev]"
	$(LATEST)/bin/python $(EXPOSE)
	$(LATEST)/bin/uv pip list --python $(LATEST)/bin/python
	$(LATEST)/bin/python -m pytest -n 2 -q $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) $(LATEST) runs .pytest_cache .hypothesis .mypy_cache .ruff_cache build *.egg-info
