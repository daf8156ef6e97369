# Set-up and the two commands of the README's Quick start: `make run` and `make test`.
# Both create .venv in the repository root when it is missing: torch 2.13.0 (CPU) first,
# then this package with its dev extras. A stamp file makes later calls skip the install
# unless pyproject.toml changed.

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.arter-installed
MANIFEST ?= manifests/stepping.json
PYTEST_ARGS ?=

export MUJOCO_GL ?= egl

.PHONY: setup run test schema lint clean-runs

setup: $(STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/arter run $(MANIFEST)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

schema: $(STAMP)
	$(BIN)/arter schema --output manifests/schema.json

lint: $(STAMP)
	$(BIN)/ruff check .

clean-runs:
	rm -rf runs
