"""The same answer on any machine (docs/exact.md §6.2): budgets count nodes, so the
JSON results (verdicts, bounds, witnesses, node counts, admissible ranges, pavings) are
identical on a quiet machine, on one loaded by four busy processes started here, and
with one or two exact-mode workers; and ``--fail-on undecided`` gives the same exit
code either way.

The reference is the quiet run of the same input; only ``timing`` (seconds) may differ.
Each run must also not have been cut by the time cap (``summary.time_limited``), which
is the one thing allowed to make results depend on the load."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import subprocess
import sys
from collections.abc import Iterator

import pytest
from cablespan.service.settings import Settings
from cablespan.service.usecases import verification_report
from support.verify_inputs import arm_input, stabilizer_input

pytestmark = pytest.mark.slow

BUSY_PROCESSES = 4


@contextlib.contextmanager
def loaded_machine(n: int = BUSY_PROCESSES) -> Iterator[None]:
    """``n`` busy Python processes (``while True: pass``) for the duration, killed after."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def results(report: dict) -> dict:
    """The report without its durations."""
    return {key: value for key, value in report.items() if key != "timing"}


def report_of(inp, workers: int = 1) -> dict:
    report = verification_report(dataclasses.replace(inp, exact_workers=workers))
    assert report["summary"]["time_limited"] is False
    return results(report)


# The time limit is a safety cap far beyond these runs (the README's paving takes about
# 50 s on a quiet 2-core machine, several times that under load): the results must come
# from the node budgets alone, so no run may be cut (`report_of` checks it).
UNCAPPED = Settings(max_time_limit_s=3600.0)
CAP = {"settings": UNCAPPED, "time_limit_s": 3600.0}

CASES = {
    "stabilizer span mode": lambda: stabilizer_input(**CAP),
    "stabilizer exact mode": lambda: stabilizer_input(mode="exact", **CAP),
    "stabilizer clearance to 0.1 mm": lambda: stabilizer_input(
        mode="exact", clearance=True, tolerance_m=1e-4, **CAP
    ),
    # docs/cli.md's admissible-range and paving examples of the shipped arm
    "arm admissible ranges": lambda: arm_input(
        admissible=True, admissible_links=["boom"], resolution_deg=15.0, **CAP
    ),
    "arm paving": lambda: arm_input(
        **CAP,
        mode="exact",
        paving_pairs=[["front-left", "finger_b"]],
        paving_resolution_m=0.5,
        paving_resolution_deg=20.0,
    ),
}


@pytest.mark.service
@pytest.mark.parametrize("case", list(CASES))
def test_identical_results_quiet_loaded_and_on_two_workers(case):
    inp = CASES[case]()
    quiet = report_of(inp)
    with loaded_machine():
        loaded = report_of(inp)
        assert loaded == quiet
    if inp.mode == "exact":
        assert report_of(inp, workers=2) == quiet
    if case == "arm admissible ranges":
        boom = quiet["admissible"][0]
        assert [r["status"] for r in boom["ranges"]][:3] == ["clear", "collision", "clear"]
        assert boom["time_limited"] is False
    if case == "arm paving":
        (paving,) = quiet["paving"]
        assert paving["time_limited"] is False and len(paving["boxes"]) == 16


def cli(*args: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "cablespan.service.cli", "verify", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


@pytest.mark.service
def test_fail_on_undecided_gives_the_same_exit_code_under_load():
    """docs/cli.md's one-node exact run of the stabilizer with a 100 mm safety margin
    leaves pairs undecided: the gate fails (exit 1) on a quiet machine and on a loaded
    one, with the same JSON."""
    args = (
        "--mode",
        "exact",
        "--margin",
        "0.1",
        "--exact-max-nodes",
        "1",
        "--fail-on",
        "undecided",
        "--time-limit",
        "120",
        "--json",
    )
    quiet = cli(*args)
    with loaded_machine():
        loaded = cli(*args)
    assert quiet.returncode == loaded.returncode == 1, (quiet.stderr, loaded.stderr)
    a, b = json.loads(quiet.stdout), json.loads(loaded.stdout)
    assert a["summary"]["verdicts"]["undecided"] > 0
    assert a["summary"]["time_limited"] is False
    assert results(a) == results(b)
    assert "warning: the time limit" not in quiet.stderr + loaded.stderr
