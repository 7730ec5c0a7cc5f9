"""Reading a live server's Prometheus metrics, and waiting for a state to be reached
(generous timeouts: a test asserts the state, never how fast it came)."""

from __future__ import annotations

import re
import time

import httpx


def metric(url: str, name: str, **labels: str) -> float:
    """The value of one sample of GET /metrics (0 when absent)."""
    text = httpx.get(f"{url}/metrics", timeout=10).text
    want = ",".join(f'{k}="{v}"' for k, v in sorted(labels.items()))
    for line in text.splitlines():
        match = re.match(r"^([a-z_]+)(?:\{(.*)\})? (\S+)$", line)
        if match and match[1] == name:
            got = ",".join(sorted((match[2] or "").split(","))) if match[2] else ""
            if got == want:
                return float(match[3])
    return 0.0


def until(predicate, timeout_s: float) -> bool:
    """Whether ``predicate()`` holds within ``timeout_s`` (polled every 20 ms)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()
