# Quick start: `make demo` and `make test`. Each creates .venv when missing and installs the project.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.isobench-installed

.PHONY: test test-fast demo bench lint install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/bandit -q -r bench ident drivers procedures -ll

# Every test, the slow ones (campaigns, recordings, CLI runs of many seconds) included.
test: lint
	$(BIN)/pytest --strict-markers -q

# The edit loop: every test not marked slow.
test-fast: lint
	$(BIN)/pytest --strict-markers -q -m "not slow"

DEMO_DIR ?= out/demo

# The acceptance campaign of the paper on the simulated bench, with a plausibly built unit.
demo: $(STAMP)
	$(BIN)/isobench model --formulation paper
	rm -rf $(DEMO_DIR)
	$(BIN)/isobench campaign run procedures/paper_acceptance.toml --sim --serial DEMO-0001 --operator demo -o $(DEMO_DIR)

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run --json benchmarks/results.json

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
