"""A real headless Chromium for browser tests, driven by playwright.

Debian's ``chromium`` (``/usr/bin/chromium``; ``make test`` and ``.ci/run`` install it
with apt-get when it is missing). Playwright never downloads a browser here: it is
given that executable. The machine's network is closed, so every background service
of the browser is switched off and each launch gets a fresh profile directory.

    with open_page() as (page, messages): page.goto(url) ...

``messages`` collects console messages and page errors as (type, text) pairs, and
every request to anything but a ``file:`` or ``data:`` URL as ("request", url).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

CHROMIUM = Path(os.environ.get("CABLESPAN_CHROMIUM", "/usr/bin/chromium"))
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


@contextlib.contextmanager
def open_page(width: int = 1400, height: int = 1000) -> Iterator[tuple[object, list]]:
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.is_file():
        raise RuntimeError(
            f"{CHROMIUM} is missing: `make test` installs Debian's chromium package "
            "(apt-get install chromium)"
        )
    messages: list[tuple[str, str]] = []
    with (
        tempfile.TemporaryDirectory(prefix="cablespan-chromium-") as profile,
        sync_playwright() as pw,
    ):
        context = pw.chromium.launch_persistent_context(
            profile,
            executable_path=str(CHROMIUM),
            headless=True,
            args=list(FLAGS),  # playwright adds --user-data-dir=<profile>
            viewport={"width": width, "height": height},
        )
        try:
            page = context.new_page()
            page.on("console", lambda m: messages.append((m.type, m.text)))
            page.on("pageerror", lambda e: messages.append(("pageerror", str(e))))

            def on_request(request) -> None:
                if not request.url.startswith(("file:", "data:", "blob:")):
                    messages.append(("request", request.url))

            page.on("request", on_request)
            yield page, messages
        finally:
            context.close()
