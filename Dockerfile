# cablespan HTTP service.
#   docker build -t cablespan .
#   docker run --rm --init -p 8000:8000 -v cablespan-data:/data cablespan
# Dependencies come from requirements.lock (pinned, with hashes; `make lock` regenerates
# it from pyproject.toml). tests/test_image.py checks this file with hadolint and runs
# the image's CMD, ENV and USER from a fresh venv with a read-only site-packages.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---------------------------------------------------------------- builder: the wheel
FROM ${PYTHON_IMAGE} AS builder
ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
WORKDIR /src
COPY requirements.lock ./
RUN python -m venv /opt/build \
    && /opt/build/bin/pip install --no-deps --require-hashes -r requirements.lock
COPY . .
# Compile every numba kernel into the source tree, so that the wheel carries them
# (geometry/*/__pycache__/*.nbi|*.nbc, see geometry/kernel_cache.py), then build the wheel.
RUN NUMBA_CACHE_DIR='' /opt/build/bin/python -m cablespan.service.cli warmup \
    && /opt/build/bin/pip wheel --no-deps --no-build-isolation --wheel-dir /wheels .

# ---------------------------------------------------------------- runtime
FROM ${PYTHON_IMAGE}
ENV PATH="/opt/cablespan/bin:${PATH}" \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    NUMBA_CACHE_DIR=/var/cache/cablespan/numba \
    CABLESPAN_DATA_DIR=/data
COPY requirements.lock /tmp/requirements.lock
COPY --from=builder /wheels /tmp/wheels
# The locked dependencies, then the wheel; `cablespan warmup` checks that every kernel
# loads from the shipped cache (it compiles any that do not, here, at build time).
RUN python -m venv /opt/cablespan \
    && pip install --no-deps --require-hashes -r /tmp/requirements.lock \
    && pip install --no-deps /tmp/wheels/cablespan-*.whl \
    && NUMBA_CACHE_DIR='' cablespan warmup \
    && rm -rf /tmp/requirements.lock /tmp/wheels \
    && mkdir -p /data /var/cache/cablespan/numba \
    && chown -R 10001:10001 /data /var/cache/cablespan
VOLUME ["/data"]
WORKDIR /srv
USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]
# uvicorn stops on SIGTERM: it stops accepting, lets running requests finish for up to
# 20 s, then stops the worker processes (the app's lifespan).
CMD ["uvicorn", "cablespan.service.app:app", "--host", "0.0.0.0", "--port", "8000", "--no-access-log", "--timeout-graceful-shutdown", "20"]
