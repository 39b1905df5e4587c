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

# The whole suite runs in the host-local namespace (unit tests on both cores; fuzz, with its
# report, and the integration tests one at a time: most of them time real processes); then the SocketCAN suite
# runs where vcan exists (directly, or under User-Mode Linux: scripts/vcan-run), or says in one
# line why it cannot.
test: $(STAMP)
	$(HOSTLOCAL) $(BIN)/python -m pytest -m "not vcan" -n 2 tests/unit $(PYTEST_ARGS)
	$(HOSTLOCAL) $(BIN)/python -m pytest -m "not vcan" tests/fuzz tests/integration $(PYTEST_ARGS)
	@scripts/vcan-run $(BIN)/python -m pytest tests/vcan -m vcan -q -rA; rc=$$?; \
	if [ $$rc -eq 77 ]; then echo "make test: vcan suite skipped (reason on the vcan-run line above)"; \
	else exit $$rc; fi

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
