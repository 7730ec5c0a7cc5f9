"""The README's main command: `make run` runs examples/demo.py, which starts the real
service, goes through the client, prints the per-cable table and writes the report
and the figures. Run here as a subprocess, as the Makefile does."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from support.pixels import assert_not_blank, png_pixels

pytestmark = [pytest.mark.service, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]


def test_demo_prints_the_table_and_writes_the_report_and_figures(tmp_path) -> None:
    run = subprocess.run(
        [sys.executable, "examples/demo.py", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    out = run.stdout
    assert "service started on http://127.0.0.1:" in out and "service stopped" in out
    assert "span mode: 18 clear, 6 contact, 0 undecided" in out
    assert "1 collision, 23 clear, 0 undecided" in out
    rows = re.findall(r"^(\d)\s+(\S.*?)\s{2,}(clear|collision|undecided)\s+(arm_\w)", out, re.M)
    assert [r[0] for r in rows] == [str(i) for i in range(1, 9)]
    assert rows[7][2:] == ("collision", "arm_z")
    assert rows[0][1] == "arm_y" and rows[4][1] == "arm_y, arm_z"
    for name in ("report.html", "spans.png", "clearance.png"):
        assert f"{tmp_path / name}" in out
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="scene-data">(.*?)</script>', page, re.S)
    scene = json.loads(m.group(1).replace("<\\/", "</"))
    assert sum(i["kind"] == "span" for i in scene["items"]) == 8
    for name in ("spans.png", "clearance.png"):
        assert_not_blank(png_pixels((tmp_path / name).read_bytes()))
