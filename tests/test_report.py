"""The HTML report and the PNG figures show what they claim.

The report of CoGiRo × the stabilizer in exact mode (one real collision, cable 8 ×
arm_z) and in span mode: its embedded scene holds the eight spans exactly as the spans
JSON gives them, every link, and one witness per verified pair whose points are those
of the verification JSON; the exact-mode cable segments are recomputed here with
scipy's rotations. A real headless Chromium then loads the file with the network
closed: no console error, no request leaves the file, a WebGL canvas exists, the
screenshot is not blank (kept as out/test-artifacts/report.png) and the drawn geometry
matches the JSON (vertex counts and bounding boxes).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.options import DeviceLimits, SweptOptions, VerifyOptions
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.service.documents import (
    SpansInput,
    VerifyInput,
    default_device_dict,
    default_device_mesh,
    default_robot_dict,
    parse_device,
)
from cablespan.service.report.figures import clearance_figure, spans_figure
from cablespan.service.report.html import verification_page
from cablespan.service.usecases import verification_report
from scipy.spatial.transform import Rotation
from support.browser import open_page
from support.pixels import assert_not_blank, png_pixels

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "out" / "test-artifacts"
COARSE = SweptOptions(step_rad=math.radians(45.0))


@pytest.fixture(scope="module")
def inputs():
    data = default_robot_dict()
    robot = robot_from_dict(data)
    workspace = workspace_from_dict(data["default_workspace"])
    entry = parse_device(default_device_dict(), default_device_mesh, DeviceLimits(), "device")
    return robot, workspace, entry


@pytest.fixture(scope="module")
def exact_page(inputs, tmp_path_factory):
    robot, workspace, entry = inputs
    inp = VerifyInput(SpansInput(robot, workspace), (entry,), VerifyOptions(), mode="exact")
    report = verification_report(inp)
    text = verification_page(inp, report, swept_options=COARSE)
    path = tmp_path_factory.mktemp("report") / "report.html"
    path.write_text(text, encoding="utf-8")
    return path, text, report


def embedded(text: str, element_id: str):
    m = re.search(rf'<script type="application/json" id="{element_id}">(.*?)</script>', text, re.S)
    assert m is not None, element_id
    return json.loads(m.group(1).replace("<\\/", "</"))


def test_report_holds_the_eight_spans_every_link_and_every_witness(inputs, exact_page) -> None:
    robot, workspace, entry = inputs
    _, text, report = exact_page
    scene = embedded(text, "scene-data")
    spans = compute_spans(robot, workspace).to_dict()["spans"]
    items = scene["items"]
    drawn = [i for i in items if i["kind"] == "span"]
    assert [i["cable"] for i in drawn] == [s["cable"] for s in spans] and len(drawn) == 8
    for item, span in zip(drawn, spans, strict=True):
        assert item["vertices"] == span["vertices"]
        n_tris = sum(len(f["vertices"]) - 2 for f in span["faces"])
        assert len(item["triangles"]) == n_tris
    links = [i["link"] for i in items if i["kind"] == "link"]
    assert links == [link.name for link in entry.device.links]
    swept = [i["link"] for i in items if i["kind"] == "swept"]
    assert swept == links
    witnesses = [i for i in items if i["kind"] == "witness"]
    assert len(witnesses) == len(report["results"]) == 24
    for item, result in zip(witnesses, report["results"], strict=True):
        assert (item["cable"], item["link"], item["verdict"]) == (
            result["cable"],
            result["link"],
            result["verdict"],
        )
        w = result["witness"]
        assert item["nearest"] == [w["cable_point_platform"], w["link_point_platform"]]
        # The drawn cable b_i -> R(θ)ᵀ(a_i − p), recomputed with scipy (XYZ intrinsic),
        # passes through the witness's nearest cable point.
        i = robot.names.index(result["cable"])
        rot = Rotation.from_euler("XYZ", w["angles_deg"], degrees=True).as_matrix()
        a = rot.T @ (robot.base_anchors[i] - np.asarray(w["position_m"]))
        b = robot.platform_anchors[i]
        np.testing.assert_allclose(item["cable_segment"], [b, a], atol=1e-9)
        c = np.asarray(w["cable_point_platform"])
        t = np.clip(np.dot(c - b, a - b) / np.dot(a - b, a - b), 0.0, 1.0)
        assert np.linalg.norm(b + t * (a - b) - c) < 1e-6
    shown = [(i["cable"], i["link"]) for i in witnesses if i["visible"]]
    assert shown == [("8", "arm_z")]  # the one real collision is drawn from the start


def test_report_records_the_inputs_and_is_self_contained(inputs, exact_page) -> None:
    robot, workspace, entry = inputs
    _, text, _ = exact_page
    recorded = embedded(text, "inputs-data")
    assert recorded["robot"] == robot.to_dict()
    assert recorded["workspace"] == workspace.to_dict()
    assert [d["name"] for d in recorded["devices"]] == [entry.device.name]
    assert recorded["options"]["mode"] == "exact"
    assert {"python", "cablespan", "numpy", "plotly", "manifold3d"} <= set(recorded["versions"])
    assert "for looking at, not for verdicts" in text
    # No external resource: no script, stylesheet or image loaded from anywhere.
    assert re.search(r"<(script|link|img)[^>]+(src|href)=\"(?!data:)", text) is None
    assert "Plotly.newPlot" in text and "plotly.js v" in text
    for verdict in ("collision", "clear", "undecided"):
        assert f"<b>{verdict}</b>" in text


def test_span_mode_report_draws_contacts(inputs, tmp_path) -> None:
    robot, workspace, entry = inputs
    inp = VerifyInput(SpansInput(robot, workspace), (entry,), VerifyOptions())
    report = verification_report(inp)
    text = verification_page(inp, report, swept_options=COARSE)
    scene = embedded(text, "scene-data")
    witnesses = [i for i in scene["items"] if i["kind"] == "witness"]
    contacts = [(r["cable"], r["link"]) for r in report["results"] if r["verdict"] == "contact"]
    assert len(contacts) == 6
    assert [(i["cable"], i["link"]) for i in witnesses if i["visible"]] == contacts
    for item, r in zip(witnesses, report["results"], strict=True):
        if r["nearest_span"] is not None:
            assert item["nearest"] == [r["nearest_span"], r["nearest_link"]]
        assert "cable_segment" not in item


@pytest.mark.slow
def test_spans_png_is_not_blank_and_shows_every_cable(inputs) -> None:
    robot, workspace, _ = inputs
    spans = compute_spans(robot, workspace).to_dict()
    data = spans_figure(spans, robot.platform_anchors.tolist())
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = png_pixels(data)
    assert_not_blank(pixels)
    # Dropping a span changes the picture: each span is drawn.
    fewer = dict(spans, spans=spans["spans"][:-1])
    assert not np.array_equal(png_pixels(spans_figure(fewer, robot.platform_anchors)), pixels)
    # Deterministic bytes.
    assert spans_figure(spans, robot.platform_anchors.tolist()) == data


@pytest.mark.slow
def test_clearance_png_has_a_bar_per_pair(exact_page) -> None:
    _, _, report = exact_page
    data = clearance_figure(report)
    pixels = png_pixels(data)
    assert_not_blank(pixels)
    # The figure grows with the number of pairs (one bar each).
    half = dict(report, results=report["results"][:12])
    assert png_pixels(clearance_figure(half)).shape[0] < pixels.shape[0]


@pytest.mark.browser
def test_report_in_a_real_chromium(inputs, exact_page) -> None:
    robot, workspace, entry = inputs
    path, text, report = exact_page
    scene = embedded(text, "scene-data")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "report.png"
    with open_page() as (page, messages):
        page.goto(path.as_uri())
        page.wait_for_function(
            "document.querySelector('#scene3d canvas') !== null"
            " && document.getElementById('scene3d')._fullLayout !== undefined",
            timeout=120_000,
        )
        page.wait_for_timeout(1500)
        canvases = page.evaluate("document.querySelectorAll('#scene3d canvas').length")
        traces = page.evaluate(
            """() => document.getElementById('scene3d').data.map(t => ({
                kind: t.meta.kind, part: t.meta.part, item: t.meta.item, visible: t.visible,
                n: t.x.length,
                lo: [Math.min(...t.x), Math.min(...t.y), Math.min(...t.z)],
                hi: [Math.max(...t.x), Math.max(...t.y), Math.max(...t.z)],
                ntri: t.i ? t.i.length : 0}))"""
        )
        page.locator("#scene3d").screenshot(path=str(shot))
    errors = [m for m in messages if m[0] in ("error", "pageerror", "request")]
    assert errors == []
    assert canvases >= 1
    assert_not_blank(png_pixels(shot.read_bytes()))
    items = scene["items"]
    meshes = [t for t in traces if t["part"] == "mesh"]
    assert [t["item"] for t in meshes] == list(range(len(items)))
    for t in meshes:
        v = np.asarray(items[t["item"]]["vertices"], dtype=float)
        assert t["n"] == v.shape[0] and t["ntri"] == len(items[t["item"]]["triangles"])
        np.testing.assert_allclose(t["lo"], v.min(axis=0), atol=1e-12)
        np.testing.assert_allclose(t["hi"], v.max(axis=0), atol=1e-12)
    spans = compute_spans(robot, workspace).to_dict()["spans"]
    span_traces = [t for t in meshes if t["kind"] == "span"]
    assert [t["n"] for t in span_traces] == [len(s["vertices"]) for s in spans]
    links = [t for t in meshes if t["kind"] == "link"]
    assert [t["n"] for t in links] == [link.vertices.shape[0] for link in entry.device.links]
    assert sum(t["kind"] == "witness" for t in meshes) == len(report["results"])
    cables = [t for t in traces if t["part"] == "cable"]
    assert len(cables) == len(report["results"])


@pytest.mark.slow
def test_cli_writes_the_figures(tmp_path, capsys) -> None:
    from cablespan.service.cli import main

    spans_png, chart_png = tmp_path / "spans.png", tmp_path / "clearance.png"
    assert main(["spans", "--figure", str(spans_png)]) == 0
    assert main(["verify", "--json", "--figure", str(chart_png)]) == 0
    out, err = capsys.readouterr()
    report = json.loads(out.splitlines()[-1])
    assert f"wrote the clearance chart (PNG) to {chart_png}" in err
    assert_not_blank(png_pixels(spans_png.read_bytes()))
    assert chart_png.read_bytes() == clearance_figure(report)
    # An unwritable path is bad input naming the option.
    assert main(["spans", "--figure", str(tmp_path / "no" / "such" / "dir.png")]) == 2
    assert "--figure" in capsys.readouterr().err
