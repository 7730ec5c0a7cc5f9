"""The machine a benchmark ran on, printed and saved beside every figure: the machine
reference (seconds of 2 million pure-Python steps ``x = (x * 1.0000001 + i) % 1000.0``,
best of 3; the targets' machine takes 0.13 s), the load average and the core count.
Machines here vary by 2.5× and are shared, so a figure is read against these.

Imported by the benchmarks as ``from machine import machine, reference_loop_s`` (a
benchmark runs as a script: its folder is on ``sys.path``).
"""

from __future__ import annotations

import os
import time


def reference_loop_s() -> float:
    """Seconds of 2 million pure-Python steps (the targets' machine: 0.13 s), best of 3."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        x = 0.0
        for i in range(2_000_000):
            x = (x * 1.0000001 + i) % 1000.0
        best = min(best, time.perf_counter() - t0)
    return best


def machine() -> dict:
    """The load average, the machine reference and the core count, now."""
    return {
        "load_average": list(os.getloadavg()),
        "reference_loop_s": reference_loop_s(),
        "cores": os.cpu_count(),
    }
