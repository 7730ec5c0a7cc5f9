# cablespan HTTP service: uvicorn serving service.app:app on port 8000.
#   docker build -t cablespan .
#   docker run --rm -p 8000:8000 cablespan
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Install the package (not in editable mode) from a throw-away copy of the sources, so
# the app runs from site-packages with its package data (the embedded CoGiRo).
COPY pyproject.toml README.md /tmp/src/
COPY geometry /tmp/src/geometry
COPY service /tmp/src/service
RUN pip install /tmp/src && rm -rf /tmp/src

RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin cablespan
WORKDIR /srv
USER cablespan

EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status != 200)"]

CMD ["uvicorn", "service.app:app", "--host", "0.0.0.0", "--port", "8000"]
