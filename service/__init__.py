"""cablespan's edge: the `cablespan` CLI and the FastAPI app around the geometry core.

One direction: ``service.http`` (the app) and ``service.cli`` (the command line) turn
their input into core values with `service.documents`, run `service.usecases`, and
turn the result back into JSON, text or files; caps and defaults are in
`service.settings`; domain errors map to HTTP statuses (RFC 9457 problem+json) and
exit codes in `service.problems`. The HTTP side never imports the CLI.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cablespan")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
