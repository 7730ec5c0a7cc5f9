"""A real uvicorn server for HTTP tests: ``live_server`` yields its base URL.

The server runs ``uvicorn cablespan.service.app:app`` in a subprocess on 127.0.0.1 and a free
port, is ready once ``GET /healthz`` answers 200, and is stopped at the end of the
test session. Tests take the `live_server` fixture of tests/conftest.py; outside
pytest, ``with LiveServer(env={...}) as url: ...``. The session server
runs with authentication off (``CABLESPAN_AUTH=off``, local use) on a temporary data
directory; tests of keys and tenants start their own with ``env``.

`ForkingServer` starts many short-lived servers quickly (for crash tests): one
supervisor process imports the app once and forks a real uvicorn server from it
on request, on the same port each time, so a test can SIGKILL and restart the server
dozens of times without paying the import each time.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
STARTUP_TIMEOUT_S = 30.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class LiveServer:
    """Context manager: start uvicorn, wait for /healthz, stop it on exit."""

    def __init__(
        self,
        app: str = "cablespan.service.app:app",
        env: Mapping[str, str] | None = None,
        args: Sequence[str] = (),
    ) -> None:
        self.app = app
        self.args = list(args)  # more uvicorn options (a repeated one: the last wins)
        self.env = {**os.environ, **(env or {})}
        self.cwd = REPO  # where uvicorn runs (its import root)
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
                    *self.args,
                ],
                cwd=self.cwd,
                env=self.env,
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

    def log(self) -> str:
        """Everything the server printed so far (read through a file of its own: the
        server writes through the shared offset of ``self._log``)."""
        with open(f"/proc/self/fd/{self._log.fileno()}", "rb") as log:
            return log.read().decode(errors="replace")

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    def terminate(self, timeout_s: float = 120.0) -> int:
        """SIGTERM the server (its graceful shutdown runs) and wait for it to exit;
        its exit code."""
        assert self._process is not None
        self._process.send_signal(signal.SIGTERM)
        code = self._process.wait(timeout=timeout_s)
        self._process = None
        return code

    def kill(self) -> None:
        """SIGKILL the server (no shutdown handlers run) and wait for it to die."""
        if self._process is not None:
            self._process.send_signal(signal.SIGKILL)
            self._process.wait()
        self._process = None

    def __exit__(self, *exc_info: object) -> None:
        self._stop()
        self._log.close()


class ForkingServer:
    """Real uvicorn servers forked on demand from one process that imported the app.

    ``with ForkingServer(env) as fs: pid = fs.start(); ...; fs.kill(pid)``. Every
    server serves ``fs.url`` (one listening socket, bound once by the supervisor)
    and runs the app's start-up (lifespan) afresh, exactly as a new process would:
    the supervisor only imports, it opens no database.
    """

    def __init__(self, env: Mapping[str, str], app: str = "cablespan.service.app:app") -> None:
        self.env = {**os.environ, **env}
        self.app = app
        self.url = ""
        self._supervisor: subprocess.Popen | None = None

    def __enter__(self) -> ForkingServer:
        self._supervisor = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--fork-supervisor", self.app],
            cwd=REPO,
            env=self.env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        self.url = f"http://127.0.0.1:{self._reply()}"
        return self

    def _reply(self) -> str:
        assert self._supervisor is not None and self._supervisor.stdout is not None
        line = self._supervisor.stdout.readline()
        if not line:
            raise RuntimeError("the fork supervisor exited")
        return line.strip()

    def start(self) -> int:
        """Fork a new server and wait until it answers /healthz; returns its pid."""
        assert self._supervisor is not None and self._supervisor.stdin is not None
        self._supervisor.stdin.write("start\n")
        pid = int(self._reply())
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return pid
            except httpx.TransportError:
                pass
            time.sleep(0.01)
        raise RuntimeError(f"forked server {pid} did not answer /healthz")

    def kill(self, pid: int) -> None:
        """SIGKILL one server and wait until it is gone (the supervisor reaps it)."""
        os.kill(pid, signal.SIGKILL)
        assert self._supervisor is not None and self._supervisor.stdin is not None
        self._supervisor.stdin.write(f"reap {pid}\n")
        if self._reply() != "reaped":
            raise RuntimeError(f"server {pid} was not reaped")

    def __exit__(self, *exc_info: object) -> None:
        if self._supervisor is not None:
            assert self._supervisor.stdin is not None
            self._supervisor.stdin.close()  # the supervisor kills its servers and exits
            self._supervisor.wait(timeout=30)
            self._supervisor = None


def _fork_supervisor(app_path: str) -> None:
    """The supervisor side of `ForkingServer`: commands on stdin, answers on stdout.

    Each server binds the port itself (SO_REUSEADDR), so that when it is killed the
    kernel closes its listening socket and resets the connections waiting in its
    backlog: a client never waits for a dead server."""
    import uvicorn
    from uvicorn.importer import import_from_string

    app = import_from_string(app_path)
    port = free_port()
    print(port, flush=True)
    children: set[int] = set()
    for line in sys.stdin:
        command, _, arg = line.strip().partition(" ")
        if command == "start":
            pid = os.fork()
            if pid == 0:
                os.dup2(2, 1)  # the server's prints must not mix with the replies
                sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind(("127.0.0.1", port))
                config = uvicorn.Config(app, log_level="warning", lifespan="on")
                uvicorn.Server(config).run(sockets=[sock])
                os._exit(0)
            children.add(pid)
            print(pid, flush=True)
        elif command == "reap":
            os.waitpid(int(arg), 0)
            children.discard(int(arg))
            print("reaped", flush=True)
    for pid in children:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


if __name__ == "__main__" and sys.argv[1:2] == ["--fork-supervisor"]:
    _fork_supervisor(sys.argv[2])
