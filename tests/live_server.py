"""A real uvicorn server for HTTP tests: ``live_server`` yields its base URL.

The server runs ``uvicorn service.app:app`` in a subprocess on 127.0.0.1 and a free
port, is ready once ``GET /healthz`` answers 200, and is stopped at the end of the
test session. Use it from a test module with::

    from live_server import live_server_fixture  # noqa: F401  (provides `live_server`)

or, outside pytest, ``with LiveServer() as url: ...``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[1]
STARTUP_TIMEOUT_S = 30.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class LiveServer:
    """Context manager: start uvicorn, wait for /healthz, stop it on exit."""

    def __init__(self, app: str = "service.app:app", env: dict[str, str] | None = None) -> None:
        self.app = app
        self.env = env  # extra environment variables, e.g. {"CABLESPAN_MAX_BODY_BYTES": "4096"}
        self.url = ""
        self._process: subprocess.Popen | None = None
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 (closed in __exit__)

    def __enter__(self) -> str:
        for _attempt in range(3):  # another process may take the port in between
            port = free_port()
            self.url = f"http://127.0.0.1:{port}"
            self._process = subprocess.Popen(
                [
                    *(sys.executable, "-m", "uvicorn", self.app),
                    *("--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"),
                ],
                cwd=REPO,
                env={**os.environ, **self.env} if self.env else None,
                stdout=self._log,
                stderr=subprocess.STDOUT,
            )
            if self._wait_ready():
                return self.url
            self._stop()
        self._log.seek(0)
        raise RuntimeError(f"uvicorn did not start:\n{self._log.read().decode(errors='replace')}")

    def _wait_ready(self) -> bool:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            if self._process is None or self._process.poll() is not None:
                return False
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return True
            except httpx.TransportError:
                pass
            time.sleep(0.05)
        return False

    def _stop(self) -> None:
        if self._process is not None and self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self._process = None

    def __exit__(self, *exc_info: object) -> None:
        self._stop()
        self._log.close()


@pytest.fixture(scope="session", name="live_server")
def live_server_fixture() -> Iterator[str]:
    """Base URL of a real uvicorn server running the app, e.g. http://127.0.0.1:41234."""
    with LiveServer() as url:
        yield url
