"""Structured logs: one JSON object per line on stderr, for the ``cablespan`` loggers.

`configure_logging` gives the ``cablespan`` logger (and its children, e.g.
``cablespan.access``) a handler that writes each record as one JSON line::

    {"time": "2026-12-15T04:55:12.345Z", "level": "info", "logger": "cablespan.access",
     "message": "POST /v1/verify 200", "request_id": "9f0c…", "method": "POST",
     "path": "/v1/verify", "route": "/v1/verify", "status": 200, "duration_ms": 18.4,
     "client": "127.0.0.1"}

Fields passed in ``extra={"fields": {...}}`` are merged into the object. Run uvicorn with
``--no-access-log`` (the image's CMD does): `cablespan.service.http.middleware.AccessLogMiddleware`
writes the access line, with the request id of `RequestIdMiddleware` and the tenant.

uvicorn's own loggers (``uvicorn``, ``uvicorn.error``, ``uvicorn.access``) write JSON
lines too: `log_config` is a `logging.config.dictConfig` dictionary for uvicorn's
``--log-config`` (``python -m cablespan.service.logs FILE`` writes it as JSON; the image
runs uvicorn with it, so even the lines uvicorn writes before it imports the app are
JSON), and `configure_logging`, run when the app is built, applies the same
configuration, so that a uvicorn started without ``--log-config`` logs JSON from then on.
"""

from __future__ import annotations

import json
import logging
import logging.config
import sys
import time
from pathlib import Path
from typing import Any

LOGGER = "cablespan"
# uvicorn's loggers: ``uvicorn.error`` (start-up, shutdown, errors; ``uvicorn`` is its
# parent) and ``uvicorn.access`` (its access lines, off with ``--no-access-log``).
UVICORN_LOGGERS = ("uvicorn", "uvicorn.error", "uvicorn.access")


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


def log_config(level: str = "info") -> dict[str, Any]:
    """The `logging.config.dictConfig` dictionary: the ``cablespan`` and uvicorn loggers
    to stderr as JSON lines, ``cablespan`` at `level` (uvicorn sets its own from its
    ``--log-level``)."""
    logger = {"handlers": ["json"], "propagate": False}
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {"json": {"()": "cablespan.service.logs.JsonFormatter"}},
        "handlers": {
            "json": {
                "class": "logging.StreamHandler",
                "formatter": "json",
                "stream": "ext://sys.stderr",
            }
        },
        "loggers": {
            LOGGER: {**logger, "level": level.upper()},
            "uvicorn": {**logger, "level": "INFO"},
            "uvicorn.error": {"level": "INFO"},  # through its parent ``uvicorn``
            "uvicorn.access": {**logger, "level": "INFO"},
        },
    }


def configure_logging(level: str = "info") -> None:
    """Route the ``cablespan`` and uvicorn loggers to stderr as JSON lines (`log_config`),
    keeping the levels uvicorn set on its loggers; idempotent: when every one of them
    already writes through a JSON handler, only the ``cablespan`` level is set."""
    # the loggers with handlers of their own (uvicorn.error writes through uvicorn)
    if all(_writes_json(logging.getLogger(n)) for n in (LOGGER, "uvicorn", "uvicorn.access")):
        logging.getLogger(LOGGER).setLevel(level.upper())
        return
    levels = {name: logging.getLogger(name).level for name in UVICORN_LOGGERS}
    logging.config.dictConfig(log_config(level))
    for name, previous in levels.items():
        if previous != logging.NOTSET:
            logging.getLogger(name).setLevel(previous)


def _writes_json(logger: logging.Logger) -> bool:
    return any(isinstance(h.formatter, JsonFormatter) for h in logger.handlers)


def main(argv: list[str] | None = None) -> int:
    """``python -m cablespan.service.logs FILE``: write `log_config` as JSON to FILE."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m cablespan.service.logs FILE", file=sys.stderr)
        return 2
    Path(args[0]).write_text(json.dumps(log_config(), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
