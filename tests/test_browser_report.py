"""The HTML report in a real headless Chromium with the network closed
(tests/support/browser.py): CoGiRo × the stabilizer in exact mode and CoGiRo × a
UR5 (6 joints, example-robot-data) hanging under the platform in span mode.

Each page opens offline (no console error, no request leaves the file), plotly.js
inflates from the page itself, a WebGL canvas exists, the drawn geometry matches the
page's scene data (trace sizes and bounding boxes), and the screenshot of the 3D view
shows the highlighted worst pair: pixels of its colour (magenta) inside the canvas.
Screenshots are kept in out/test-artifacts/.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.options import DeviceLimits, SweptOptions, VerifyOptions
from cablespan.service.documents import (
    SpansInput,
    VerifyInput,
    default_device_dict,
    default_device_mesh,
    default_robot_dict,
    parse_device,
)
from cablespan.service.report.figures import HIGHLIGHT
from cablespan.service.report.html import embedded_json, verification_page
from cablespan.service.usecases import verification_report
from matplotlib.colors import to_rgb
from support.browser import open_page
from support.pixels import assert_not_blank, png_pixels
from support.robot_packages import arm

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "out" / "test-artifacts"
pytestmark = [pytest.mark.browser, pytest.mark.slow]


def cogiro():
    data = default_robot_dict()
    return robot_from_dict(data), workspace_from_dict(data["default_workspace"])


def page_of(inp: VerifyInput, tmp: Path, name: str, swept: SweptOptions | None = None):
    report = verification_report(inp)
    text = verification_page(inp, report, swept_options=swept)
    path = tmp / f"{name}.html"
    path.write_text(text, encoding="utf-8")
    return path, text, report


def screenshot(path: Path, name: str) -> tuple[np.ndarray, list, list]:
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
                kind: t.meta.kind, part: t.meta.part, item: t.meta.item,
                n: t.x.length, ntri: t.i ? t.i.length : 0,
                lo: [Math.min(...t.x), Math.min(...t.y), Math.min(...t.z)],
                hi: [Math.max(...t.x), Math.max(...t.y), Math.max(...t.z)]}))"""
        )
        page.locator("#scene3d").screenshot(path=str(shot))
    return png_pixels(shot.read_bytes()), messages, traces


def highlighted_pixels(pixels: np.ndarray) -> int:
    """Pixels of the highlight's hue: red and blue alike and well above green (the
    shading of the lit mesh changes brightness, not the hue)."""
    rgb = np.round(pixels[..., :3] * 255).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    hot = np.round(np.array(to_rgb(HIGHLIGHT)) * 255).astype(int)
    assert hot[0] > 200 and hot[1] < 20 and hot[2] > 200
    return int(((r > 110) & (b > 110) & (np.abs(r - b) < 45) & (g < 0.45 * np.minimum(r, b))).sum())


def check_page(text: str, messages: list, traces: list, pixels: np.ndarray) -> None:
    errors = [m for m in messages if m[0] in ("error", "pageerror", "request")]
    assert errors == []
    assert_not_blank(pixels)
    assert highlighted_pixels(pixels) > 150
    scene = embedded_json(text, "scene-data")
    items = scene["items"]
    meshes = [t for t in traces if t["part"] == "mesh"]
    for t in meshes:
        item = items[t["item"]]
        assert t["n"] == item["vertices"] and t["ntri"] == item["triangles"]
        np.testing.assert_allclose(t["lo"], item["bounds"][0], atol=1e-6)
        np.testing.assert_allclose(t["hi"], item["bounds"][1], atol=1e-6)
    drawn = {t["item"] for t in meshes}
    assert drawn == {k for k, i in enumerate(items) if "vertices" in i}


def test_stabilizer_exact_report_in_chromium(tmp_path) -> None:
    robot, workspace = cogiro()
    entry = parse_device(default_device_dict(), default_device_mesh, DeviceLimits(), "device")
    inp = VerifyInput(SpansInput(robot, workspace), (entry,), VerifyOptions(), mode="exact")
    path, text, _ = page_of(inp, tmp_path, "report", SweptOptions(step_rad=math.radians(45)))
    pixels, messages, traces = screenshot(path, "report")
    check_page(text, messages, traces, pixels)
    # Without the highlight the same view has (almost) none of its colour: the pixels
    # counted are the worst pair's, not a cable's or a verdict's.
    plain = text.replace(HIGHLIGHT, "#455a64")
    other = tmp_path / "plain.html"
    other.write_text(plain, encoding="utf-8")
    pixels, _, _ = screenshot(other, "report-plain")
    assert highlighted_pixels(pixels) < 20


def test_ur5_report_in_chromium(tmp_path) -> None:
    robot, workspace = cogiro()
    entry = arm("ur5")
    assert len(entry.sweep.names) == 6
    inp = VerifyInput(SpansInput(robot, workspace), (entry,), VerifyOptions(time_limit_s=60.0))
    path, text, _ = page_of(inp, tmp_path, "report-ur5")
    pixels, messages, traces = screenshot(path, "report-ur5")
    check_page(text, messages, traces, pixels)
    scene = embedded_json(text, "scene-data")
    # The wrist's swept volume (6 coordinates) is left out with a note, and the page
    # says so; the report is written all the same.
    assert any("not drawn" in n for n in scene["notes"])
    assert "not drawn" in text
