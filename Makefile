# Two commands from a fresh clone:
#   make run    set up .venv, start the service on loopback, verify the stabilizer through the
#               client (span, then exact mode), print the table, write the report and figures
#   make test   set up .venv, lint, and run the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

CHROMIUM := /usr/bin/chromium

.PHONY: run test lint bench openapi clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/python examples/demo.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# The browser test drives Debian's chromium (never a downloaded browser build).
$(CHROMIUM):
	apt-get update -qq
	DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium

test: lint $(CHROMIUM)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_spans.py
	$(BIN)/python benchmarks/bench_verify.py
	$(BIN)/python benchmarks/bench_exact.py

openapi: $(STAMP)
	$(BIN)/python -m service.openapi_export openapi/openapi.json

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
