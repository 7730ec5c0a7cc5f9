# Two commands from a fresh clone:
#   make run    set up .venv, start the service on loopback, verify the stabilizer through the
#               client (span, then exact mode), print the table, write the report and figures
#   make test   set up .venv, lint, and run the test suite
# `make test-fast` is the inner loop: the tests not marked slow, service or browser
# (tests/README.md).
# Setting up .venv ends with `cablespan warmup`: the numba kernels are compiled once, at
# install time, not on the first call.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

CHROMIUM := /usr/bin/chromium

# pytest-xdist: the suite on two worker processes; the tests of a module that share a
# module-scoped fixture stay on one worker (tests/README.md, tests/conftest.py).
# `make test XDIST=` runs it in one process.
XDIST ?= -n 2 --dist loadgroup

.PHONY: run test test-fast lint bench openapi docs clean lock wheel postgres podman image

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	# A robot description from the registry for tests/test_urdf_package.py: its URDF and
	# STL meshes (4.3 MB). Not a test extra: its Requires-Dist (pin, xacro) would come
	# along, and reading the files needs neither.
	$(BIN)/pip install -q --no-deps 'robot_properties_fingers==2.0.2'
	# Real arms for the tests and benchmarks (UR5, Panda, Kinova with COLLADA meshes, ...):
	# example-robot-data's URDFs and meshes (BSD-3-Clause), read from its data folder only.
	$(BIN)/pip install -q --no-deps 'example-robot-data==6.0.0'
	NUMBA_CACHE_DIR= $(BIN)/cablespan warmup --prune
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

# The PostgreSQL tests start a real server (tests/support/postgres.py: initdb and pg_ctl
# in a temporary directory). Debian's postgresql is installed when neither PATH nor
# /usr/lib/postgresql/*/bin has them; its own cluster is not started.
postgres:
	@if { command -v initdb && command -v pg_ctl; } >/dev/null 2>&1 \
		|| ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1; then :; else \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; \
	fi

# The image test (tests/test_image.py) builds and runs the real image with podman
# (tests/support/podman.py): Debian's podman and runc, and debootstrap for its base.
podman:
	@if command -v podman && command -v runc && command -v debootstrap; then :; else \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
			podman runc debootstrap; \
	fi >/dev/null

# The image, built with podman on a bootstrapped Debian base (cached in ~/.cache/cablespan).
image: $(STAMP) podman
	$(BIN)/python tests/support/podman.py

test: lint $(CHROMIUM) postgres podman
	$(BIN)/python -m pytest $(XDIST)

test-fast: $(STAMP)
	$(BIN)/python -m pytest $(XDIST) -m "not slow and not service and not browser"

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_spans.py
	$(BIN)/python benchmarks/bench_verify.py
	$(BIN)/python benchmarks/bench_exact.py

openapi: $(STAMP)
	$(BIN)/python -m cablespan.service.http.openapi_export openapi/openapi.json

# docs/limits.md's generated table: every limit and default, from
# cablespan.geometry.limits (tests/test_limits.py checks it is current).
docs: $(STAMP)
	$(BIN)/python -m cablespan.geometry.limits docs/limits.md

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
