# make run   — set up .venv from pyproject.toml and start the explorer
# make test  — set up .venv and run the whole test suite (browser tests need Debian's chromium)
# make bench — timing benchmark: prints a table and writes bench/results.json
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	@# Compile the numba kernels once into their cache, so every later process starts fast.
	$(BIN)/flexarm simulate --preset paper > /dev/null
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/flexarm serve $(ARGS)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q $(ARGS)

bench: $(STAMP)
	$(BIN)/python bench/bench.py $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
