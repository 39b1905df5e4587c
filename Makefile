# suspension-bench: the two commands of the quick start are `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
HOSTLOCAL := scripts/hostlocal
PYTEST_ARGS ?=

.PHONY: run test lint bench test-vcan fuzz soak clean venv

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(HOSTLOCAL) $(BIN)/bench run

test: $(STAMP)
	$(HOSTLOCAL) $(BIN)/python -m pytest $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(HOSTLOCAL) $(BIN)/python -m bench_suite

test-vcan: $(STAMP)
	scripts/vcan-run $(BIN)/python -m pytest tests/vcan -m vcan

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
