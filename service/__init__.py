"""cablespan's edge: the `cablespan` CLI and the FastAPI app around the geometry core.

Each entry point turns its input into arrays, calls one geometry function and turns
the result back into text, JSON or files. Domain errors map to HTTP statuses and
exit codes in `service.errors`.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cablespan")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
