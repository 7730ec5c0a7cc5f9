"""Structured logs: one JSON object per line on stderr, for the ``cablespan`` loggers.

`configure_logging` gives the ``cablespan`` logger (and its children, e.g.
``cablespan.access``) a handler that writes each record as one JSON line::

    {"time": "2026-12-15T04:55:12.345Z", "level": "info", "logger": "cablespan.access",
     "message": "POST /v1/verify 200", "request_id": "9f0c…", "method": "POST",
     "path": "/v1/verify", "route": "/v1/verify", "status": 200, "duration_ms": 18.4,
     "client": "127.0.0.1"}

Fields passed in ``extra={"fields": {...}}`` are merged into the object. Run uvicorn with
``--no-access-log`` (the image's CMD does): `cablespan.service.http.middleware.AccessLogMiddleware`
writes the access line, with the request id of `RequestIdMiddleware`.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from typing import Any

LOGGER = "cablespan"


class JsonFormatter(logging.Formatter):
    """A log record as one line of JSON (UTC time, level, logger, message, fields)."""

    def format(self, record: logging.LogRecord) -> str:
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        entry: dict[str, Any] = {
            "time": f"{stamp}.{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        entry.update(getattr(record, "fields", {}) or {})
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure_logging(level: str = "info") -> None:
    """Route the ``cablespan`` loggers to stderr as JSON lines, at `level` (idempotent)."""
    logger = logging.getLogger(LOGGER)
    logger.setLevel(level.upper())
    logger.propagate = False
    if not any(getattr(h, "_cablespan_json", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(JsonFormatter())
        handler._cablespan_json = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
