"""The interference and trajectory HTML reports, fetched from a real uvicorn
(``POST /v1/interference?format=html``, ``POST /v1/trajectory?format=html``: the
executor computes the checks and renders the page), opened in a real headless Chromium
with the network closed (tests/support/browser.py).

Each page opens offline (no console error, no request leaves the file), plotly.js
inflates from the page itself and draws a WebGL canvas; every kind of interference the
report holds (cable–cable, cable–platform, cable–environment, link–environment and,
along the trajectory, cable–link) has its pair drawn highlighted: the label trace of
the pair, its own object (the second cable, the obstacle, the platform's body, the
device's link) in the highlight colour in the pair's legend group, and the screenshot
shows that colour, which the same page without it does not. Screenshots are kept in
out/test-artifacts/.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cablespan.service.report.figures import HIGHLIGHT
from cablespan.service.report.html import embedded_json
from matplotlib.colors import to_rgb
from support.browser import open_page
from support.documents import stabilizer_trajectory
from support.pixels import assert_not_blank, png_pixels

from cablespan.client import Client, device_document

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "out" / "test-artifacts"
FRAME = ROOT / "examples" / "cogiro_frame.json"
BODY = ROOT / "examples" / "cogiro_platform_body.json"
pytestmark = [pytest.mark.browser, pytest.mark.slow]

TRAJECTORY = stabilizer_trajectory()


def documents() -> dict:
    import json

    return {
        "environment": json.loads(FRAME.read_text()),
        "platform_body": json.loads(BODY.read_text()),
    }


def screenshot(path: Path, name: str):
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / f"{name}.png"
    with open_page() as (page, messages):
        page.goto(path.as_uri())
        page.wait_for_function(
            "document.body.dataset.plotted === 'yes'"
            " && document.querySelector('#scene3d canvas') !== null",
            timeout=120_000,
        )
        page.wait_for_timeout(1000)
        traces = page.evaluate(
            """() => document.getElementById('scene3d').data.map(t => ({
                name: t.name, group: t.legendgroup || '', type: t.type,
                colour: t.color || (t.line && t.line.color) || ''}))"""
        )
        page.locator("#scene3d").screenshot(path=str(shot))
    return png_pixels(shot.read_bytes()), messages, traces


def highlighted_pixels(pixels: np.ndarray) -> int:
    """Pixels of the highlight's hue (as tests/test_browser_report.py counts them)."""
    rgb = np.round(pixels[..., :3] * 255).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    hot = np.round(np.array(to_rgb(HIGHLIGHT)) * 255).astype(int)
    assert hot[0] > 200 and hot[1] < 20 and hot[2] > 200
    return int(((r > 110) & (b > 110) & (np.abs(r - b) < 45) & (g < 0.45 * np.minimum(r, b))).sum())


def check_page(text: str, tmp_path: Path, name: str, kinds: list[str]) -> None:
    path = tmp_path / f"{name}.html"
    path.write_text(text, encoding="utf-8")
    pixels, messages, traces = screenshot(path, name)
    assert [m for m in messages if m[0] in ("error", "pageerror", "request")] == []
    assert_not_blank(pixels)
    assert highlighted_pixels(pixels) > 150
    report = embedded_json(text, "report-data")
    assert [c["check"] for c in report["checks"]] == kinds
    figure = embedded_json(text, "figure-data")
    assert len(traces) == len(figure["data"])  # everything in the page was drawn
    labels = {t["group"]: t["name"] for t in traces if " × " in t["name"]}
    for kind in kinds:  # each kind has a highlighted pair, its own object in magenta
        groups = [g for g, label in labels.items() if label.startswith(f"{kind}: ")]
        assert groups, kind
        own = [t for t in traces if t["group"] in groups and t["colour"] == HIGHLIGHT]
        want = {
            "cable-cable": "scatter3d",
            "environment": None,  # the obstacle: a box or mesh (mesh3d), a capsule (line)
            "cable-platform": "mesh3d",
            "device-environment": "mesh3d",
            "cable-link": "mesh3d",
        }[kind]
        extra = [t for t in own if t["name"].startswith("cable ") is False]
        if want == "scatter3d":  # the two cables of the pair, thick
            assert sum(t["name"].startswith("cable ") for t in own) >= 2
        else:
            assert extra and (want is None or any(t["type"] == want for t in extra)), kind
    # The same view without the highlight colour has (almost) none of it.
    plain = tmp_path / f"{name}-plain.html"
    plain.write_text(text.replace(HIGHLIGHT, "#455a64"), encoding="utf-8")
    pixels, _, _ = screenshot(plain, f"{name}-plain")
    assert highlighted_pixels(pixels) < 20


def test_interference_report_over_http_in_chromium(live_server, tmp_path) -> None:
    body = {**documents(), "device": device_document(None), "max_nodes": 2000}
    with Client(live_server, progress=False) as api:
        text = api.interference_html(**body)
    kinds = ["cable-cable", "environment", "cable-platform", "device-environment"]
    check_page(text, tmp_path, "interference-report", kinds)


def test_trajectory_report_over_http_in_chromium(live_server, tmp_path) -> None:
    with Client(live_server, progress=False) as api:
        text = api.trajectory_html(trajectory=TRAJECTORY, **documents())
        same = api.trajectory(trajectory=TRAJECTORY, **documents()).raw
    kinds = ["cable-link", "cable-cable", "environment", "cable-platform", "device-environment"]
    check_page(text, tmp_path, "trajectory-report", kinds)
    assert embedded_json(text, "report-data")["checks"] == same["checks"]
    assert 'id="pairs"' in text and "<th>time</th>" in text
