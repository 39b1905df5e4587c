# suspension-bench: the two commands of the quick start are `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
HOSTLOCAL := scripts/hostlocal
PYTEST_ARGS ?=

.PHONY: run test lint docs bench test-vcan fuzz soak clean venv

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(HOSTLOCAL) $(BIN)/bench run

# The whole suite (scripts/test-suite): the unit tests and the integration tests that need no
# real time on both cores; fuzz, with its report; then the tests whose nodes run on the real-time
# clock one at a time, with the SocketCAN suite beside them (under User-Mode Linux where the
# kernel has no CAN: scripts/vcan-run, or one line saying why it cannot run).
test: $(STAMP)
	scripts/test-suite $(BIN)/python $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# The docs site (mkdocs, API reference from the docstrings) into site/; any warning fails.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

bench: $(STAMP)
	$(HOSTLOCAL) $(BIN)/python -m bench_suite

# The SocketCAN suite, then a user's ECU test (examples/test_my_ecu.py, the pytest plugin) on vcan0.
test-vcan: $(STAMP)
	scripts/vcan-run $(BIN)/python -m pytest tests/vcan -m vcan -rA
	PYTEST_DISABLE_PLUGIN_AUTOLOAD=1 scripts/vcan-run $(BIN)/python -m pytest -p tools.pytest_plugin \
	  -q -p no:cacheprovider examples/test_my_ecu.py --bench-interface socketcan --bench-channel vcan0

# atheris (coverage-guided) is optional: installed here if it can be, else hypothesis only.
fuzz: $(STAMP)
	@$(BIN)/python -c "import atheris" 2>/dev/null || $(BIN)/python -m pip install -q atheris \
	  || echo "make fuzz: atheris did not install; hypothesis harnesses only"
	$(BIN)/python tests/fuzz/run_fuzz.py --examples 100000 --report bench/results/fuzz.json

# The 1 kHz closed loop for SOAK_SECONDS (default 30 min; CI: make soak SOAK_SECONDS=60).
SOAK_SECONDS ?= 1800
soak: $(STAMP)
	SOAK_SECONDS=$(SOAK_SECONDS) $(HOSTLOCAL) $(BIN)/python -m bench_suite soak

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache site
