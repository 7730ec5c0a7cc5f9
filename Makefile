# Two commands from a fresh clone:
#   make run    set up .venv, print CoGiRo's certified spans, verify the stabilizer (span and exact verdicts)
#   make test   set up .venv, lint, and run the test suite
# Setting up .venv ends with `cablespan warmup`: the numba kernels are compiled once, at
# install time, not on the first call.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench openapi clean lock wheel

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	NUMBA_CACHE_DIR= $(BIN)/cablespan warmup --prune
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/cablespan spans
	$(BIN)/cablespan verify --mode exact

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_spans.py
	$(BIN)/python benchmarks/bench_verify.py
	$(BIN)/python benchmarks/bench_exact.py

openapi: $(STAMP)
	$(BIN)/python -m service.openapi_export openapi/openapi.json

# requirements.lock: every dependency pinned with its hashes, for the image (Dockerfile).
lock: $(STAMP)
	$(BIN)/pip install -q 'uv>=0.4,<1'
	$(BIN)/uv pip compile pyproject.toml --extra build --generate-hashes --python-version 3.11 \
		--python-platform x86_64-manylinux_2_28 --no-header -o requirements.lock

# dist/cablespan-*.whl, carrying the compiled kernels of this machine's CPU.
wheel: $(STAMP)
	NUMBA_CACHE_DIR= $(BIN)/cablespan warmup --prune
	$(BIN)/pip wheel -q --no-deps --no-build-isolation --wheel-dir dist .

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
