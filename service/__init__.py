"""cablespan's edge: the `cablespan` CLI and the FastAPI app around the geometry core.

One direction: ``cablespan.service.http`` (the app) and ``cablespan.service.cli`` (the command
line) turn
their input into core values with `cablespan.service.documents`, run `cablespan.service.usecases`,
and
turn the result back into JSON, text or files; caps and defaults are in
`cablespan.service.settings`; domain errors map to HTTP statuses (RFC 9457 problem+json) and
exit codes in `cablespan.service.problems`. The HTTP side never imports the CLI.
"""

from __future__ import annotations

from cablespan import __version__

__all__ = ["__version__"]
