# The whole set-up is two commands (see README.md):
#   make run    create .venv, install, run the main job
#   make test   create .venv, install with the test extra, run ruff and the tests
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
RUN_ARGS ?=

.PHONY: run test venv lint

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

venv: $(BIN)/activate

run: venv
	$(BIN)/pip install --quiet -e .
	$(BIN)/swarm-bridge sim --config configs/aggregation.toml --out runs/aggregation $(RUN_ARGS)

test: venv
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

lint: venv
	$(BIN)/ruff check .
