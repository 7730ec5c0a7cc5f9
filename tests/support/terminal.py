"""The console script under a pseudo-terminal: `run_cli` runs ``cablespan ARGS`` with its
stderr (and, if asked, its stdout) on one end of `os.openpty`, as a terminal would, and
returns what it wrote there; the other stream is a pipe."""

from __future__ import annotations

import os
import select
import subprocess
import sys
from pathlib import Path

CONSOLE_SCRIPT = Path(sys.executable).parent / "cablespan"


def _drain(fd: int, process: subprocess.Popen) -> bytes:
    """Everything written to the pseudo-terminal's master ``fd`` until the process ends."""
    chunks = []
    while True:
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                data = os.read(fd, 65536)
            except OSError:  # the slave side closed (Linux: EIO)
                break
            if not data:
                break
            chunks.append(data)
        elif process.poll() is not None:
            ready, _, _ = select.select([fd], [], [], 0.2)
            if not ready:
                break
    return b"".join(chunks)


def run_cli(args: list[str], *, stderr_tty: bool, stdout_tty: bool = False) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``cablespan ARGS``, with stderr (and stdout) on a
    pseudo-terminal of 120 columns when asked, else pipes."""
    env = {**os.environ, "COLUMNS": "120", "LINES": "40", "TERM": "xterm-256color"}
    env.pop("NO_COLOR", None)
    master, slave = os.openpty() if (stderr_tty or stdout_tty) else (None, None)
    try:
        process = subprocess.Popen(
            [str(CONSOLE_SCRIPT), *args],
            stdout=slave if stdout_tty else subprocess.PIPE,
            stderr=slave if stderr_tty else subprocess.PIPE,
            env=env,
        )
        if slave is not None:
            os.close(slave)
            tty = _drain(master, process).decode("utf-8", errors="replace")
        out, err = process.communicate(timeout=300)
    finally:
        if master is not None:
            os.close(master)
    stdout = tty if stdout_tty else out.decode()
    stderr = tty if stderr_tty else err.decode()
    return process.returncode, stdout, stderr
