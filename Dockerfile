# cablespan HTTP service (docs/deploy.md).
#   docker build -t cablespan .
#   docker run --rm --init -p 8000:8000 -v cablespan-data:/data cablespan
# Dependencies come from requirements.lock (pinned, with hashes; `make lock` regenerates
# it from pyproject.toml). tests/test_image.py checks this file with hadolint; it builds
# and runs the image with podman (tests/support/podman.py).
#
# The base is pinned by digest (the tag python:3.11-slim-bookworm moves with every
# rebuild upstream). To move to a newer one:
#   docker buildx imagetools inspect python:3.11-slim-bookworm --format '{{json .Manifest.Digest}}'
# and replace the digest below. A build on another base passes it as a build argument:
#   podman build --build-arg PYTHON_IMAGE=localhost/base .
ARG PYTHON_IMAGE=python:3.11-slim-bookworm@sha256:a83ba18aef0f865b1a4a611c2cf460fe446f2795673bbb9fe43be570439e3b39

# ---------------------------------------------------------------- builder
# Everything the runtime does not need stays in this stage: the lock file, pip, setuptools
# and wheel, the sources.
FROM ${PYTHON_IMAGE} AS builder
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
# binutils' strip, for the shared objects below (bookworm's version, as the base's).
RUN apt-get update \
    && apt-get install -y --no-install-recommends binutils=2.40-2 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY requirements.lock ./
# /opt/cablespan, the runtime venv: the locked dependencies (with the build tools,
# setuptools and wheel, removed below). A layer of its own: cached while the lock holds.
RUN python -m venv /opt/cablespan \
    && /opt/cablespan/bin/pip install --no-deps --require-hashes -r requirements.lock
COPY . .
# Install the package (no build isolation: setuptools and wheel come from the lock). Then
# out go what only building or testing uses: pip, setuptools, wheel, Cython (python-fcl
# declares it, its compiled module does not import it), the third-party test suites,
# numpy's C headers and the type stubs; the shared objects lose their debug information
# and static symbol tables (about 120 MB: uvloop, fcl and kiwisolver ship DWARF, llvmlite
# and pyarrow full symbol tables; the dynamic symbols stay). A file that the loader
# refuses once stripped (`ld.so --list`) is put back as it was: strip misaligns the
# segments of some that auditwheel rewrote with patchelf (numpy's OpenBLAS, numba's
# OpenMP layer). `cablespan warmup` compiles every numba kernel
# into the package's own __pycache__ (geometry/kernel_cache.py seeds the runtime's
# NUMBA_CACHE_DIR from there), and uvicorn's log configuration is written
# (service/logs.py; -P: not the /src tree on sys.path).
RUN /opt/cablespan/bin/pip install --no-deps --no-build-isolation . \
    && /opt/cablespan/bin/pip uninstall -y -q setuptools wheel cython pip \
    && site="$(/opt/cablespan/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" \
    && find "$site" -type d -name tests -prune -exec rm -rf {} + \
    && find "$site" -type d -name include -path '*/numpy/*' -prune -exec rm -rf {} + \
    && find "$site" -name '*.pyi' -delete \
    && find "$site" -type f -name '*.so*' -exec sh -c 'for f; do cp -p "$f" "$f.orig" \
        && strip --strip-unneeded "$f" && /lib64/ld-linux-x86-64.so.2 --list "$f" >/dev/null 2>&1 \
        && rm "$f.orig" || mv "$f.orig" "$f"; done' sh {} + \
    && rm -f /opt/cablespan/bin/activate* \
    && NUMBA_CACHE_DIR='' /opt/cablespan/bin/cablespan warmup \
    && /opt/cablespan/bin/python -P -m cablespan.service.logs /opt/cablespan/logging.json

# ---------------------------------------------------------------- runtime
FROM ${PYTHON_IMAGE}
ENV PATH="/opt/cablespan/bin:${PATH}" \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/var/cache/cablespan/numba \
    CABLESPAN_DATA_DIR=/data \
    UVICORN_HOST=0.0.0.0 \
    UVICORN_PORT=8000
COPY --from=builder /opt/cablespan /opt/cablespan
RUN mkdir -p /data /var/cache/cablespan/numba \
    && chown -R 10001:10001 /data /var/cache/cablespan
VOLUME ["/data"]
WORKDIR /srv
USER 10001:10001
EXPOSE 8000
# Readiness, not liveness: healthy once the database takes a write and a worker is ready
# (an error or a 503 raises: exit 1).
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('UVICORN_PORT', '8000') + '/readyz', timeout=4)"]
# uvicorn listens on UVICORN_HOST:UVICORN_PORT (0.0.0.0:8000 unless `-e` says otherwise).
# It stops on SIGTERM: it stops accepting, lets running requests finish for up to 20 s,
# then stops the worker processes (the app's lifespan). Every log line is JSON
# (--log-config: service/logs.py); the app writes the access lines itself.
CMD ["uvicorn", "cablespan.service.app:app", "--no-access-log", "--log-config", "/opt/cablespan/logging.json", "--timeout-graceful-shutdown", "20"]
