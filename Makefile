# Set-up and the two entry points of README: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean chromium

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/eetrack demo --out demo_output --overwrite

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks experiments

# the viewer's browser tests need chromium: installed here when absent (never fails; without it
# tests/test_viewer.py skips them and says why)
chromium:
	sh tools/install_chromium.sh

test: lint chromium
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_tracking.py

clean:
	rm -rf $(VENV) demo_output
