# The whole set-up is two commands (see README.md):
#   make run    create .venv, install, fly a 10-vehicle SITL swarm (runs/sitl)
#   make test   create .venv, install with the test extra, run ruff and the tests
#               (on TEST_WORKERS pytest-xdist workers, the long tests first: tests/conftest.py)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
RUN_ARGS ?=
TEST_WORKERS ?= 4

.PHONY: run test venv lint

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

venv: $(BIN)/activate

run: venv
	$(BIN)/pip install --quiet -e .
	$(BIN)/swarm-bridge sitl --config configs/aggregation.toml --n 10 --out runs/sitl $(RUN_ARGS)

test: venv
	$(BIN)/pip install --quiet -e '.[test]'
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder --durations=25

lint: venv
	$(BIN)/ruff check .
