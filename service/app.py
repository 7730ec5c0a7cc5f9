"""The ASGI app for ``uvicorn service.app:app``, configured from the environment
(`service.settings`). Build other configurations with `service.http.app.create_app`."""

from __future__ import annotations

from service.http.app import create_app

app = create_app()
