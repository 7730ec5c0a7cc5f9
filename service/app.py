"""The ASGI app for ``uvicorn cablespan.service.app:app``, configured from the environment
(`cablespan.service.settings`). Build other configurations with
`cablespan.service.http.app.create_app`."""

from __future__ import annotations

from cablespan.service.http.app import create_app

app = create_app()
