# make run   — set up .venv from pyproject.toml and start the explorer
# make test  — set up .venv and run the whole test suite (browser tests need Debian's chromium)
# make bench — timing benchmark: prints a table and writes bench/results.json
# make soak  — a class on one server for ten minutes (30 websocket clients, 2 Chromium tabs)
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
COMPILED := flexarm_core/integrator$(shell $(PYTHON) -c "import sysconfig; print(sysconfig.get_config_var('EXT_SUFFIX'))")

.PHONY: run test bench soak lint clean

# The editable install also compiles flexarm_core/integrator.py into a C extension (setup.py).
$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# ... and this compiles it again whenever it changes (make cannot see the extension an
# install in this same run has just built, hence the test).
$(COMPILED): flexarm_core/integrator.py | $(STAMP)
	@test $@ -nt $< || $(BIN)/pip install --quiet --no-deps -e .

run: $(COMPILED)
	$(BIN)/flexarm serve $(ARGS)

test: $(COMPILED)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q $(ARGS)

bench: $(COMPILED)
	$(BIN)/python bench/bench.py $(ARGS)

soak: $(COMPILED)
	$(BIN)/python bench/soak.py $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build flexarm_core/*.c flexarm_core/*.so
