"""The HTML report and the PNG figures show what they claim.

The report of CoGiRo × the stabilizer in exact mode (one real collision, cable 8 ×
arm_z) and in span mode: the headline names the worst pair in millimetres and degrees;
the table lists the pairs most severe first; the embedded scene clips the eight spans
to the view box (checked on a grid against the spans JSON's own faces), holds every
link and one witness per verified pair whose points are those of the verification
JSON (the exact-mode cable segments recomputed here with scipy's rotations); the
legend is grouped and the worst pair labelled; the inputs are collapsed. The page
in a real Chromium: tests/test_browser_report.py.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import math
import re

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
from cablespan.service.report.figures import HIGHLIGHT, clearance_figure, spans_figure
from cablespan.service.report.html import verification_page
from cablespan.service.usecases import verification_report
from scipy.spatial.transform import Rotation
from support.pixels import assert_not_blank, png_pixels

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


def inside_span(span: dict, points: np.ndarray, tol: float) -> np.ndarray:
    """Each point's membership of a span polyhedron, from the spans JSON's faces."""
    ok = np.ones(len(points), dtype=bool)
    for f in span["faces"]:
        n, p = np.asarray(f["normal"]), np.asarray(f["point"])
        ok &= (points - p) @ n <= tol
    return ok


@pytest.mark.slow
def test_scene_clips_the_eight_spans_to_the_view_box(inputs, exact_page) -> None:
    from scipy.spatial import Delaunay

    robot, workspace, _ = inputs
    _, text, _ = exact_page
    scene = embedded(text, "scene-data")
    fig = embedded(text, "figure-data")
    lo, hi = np.asarray(scene["box"]["min"]), np.asarray(scene["box"]["max"])
    spans = compute_spans(robot, workspace).to_dict()["spans"]
    items = scene["items"]
    drawn = [i for i in items if i["kind"] == "span"]
    assert [i["cable"] for i in drawn] == [s["cable"] for s in spans] and len(drawn) == 8
    assert all(i["clipped"] for i in drawn)
    # The view box is a cube around the device, far smaller than the spans.
    extent = np.ptp(np.concatenate([np.asarray(s["vertices"]) for s in spans]), axis=0)
    assert np.allclose(hi - lo, (hi - lo)[0]) and (hi - lo)[0] < 0.5 * extent.max()
    links = [i for i in items if i["kind"] == "link"]
    device_lo = np.min([i["bounds"][0] for i in links], axis=0)
    device_hi = np.max([i["bounds"][1] for i in links], axis=0)
    assert np.all(lo < device_lo) and np.all(hi > device_hi)
    meshes = {t["meta"]["item"]: t for t in fig["data"] if t["meta"]["part"] == "mesh"}
    # A grid over the box: a point is in the drawn piece iff it is in the span (an
    # independent membership from the spans JSON) and in the box, except within a
    # grid step of the boundary.
    g = np.linspace(0.0, 1.0, 24)
    grid = lo + (hi - lo) * np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    step = float((hi - lo)[0]) / 23
    for k, (item, span) in enumerate(zip(drawn, spans, strict=True)):
        index = items.index(item)
        trace = meshes.get(index)
        if trace is None:
            assert not inside_span(span, grid, -step).any()
            continue
        v = np.column_stack([trace["x"], trace["y"], trace["z"]])
        assert np.all(v >= lo - 1e-6) and np.all(v <= hi + 1e-6)
        assert inside_span(span, v, 1e-5).all(), k
        inner = inside_span(span, grid, -step)
        outer = inside_span(span, grid, step)
        drawn_in = Delaunay(v).find_simplex(grid) >= 0
        assert np.all(drawn_in[inner]) and not np.any(drawn_in & ~outer)


def test_report_holds_every_link_and_every_witness(inputs, exact_page) -> None:
    robot, _, entry = inputs
    _, text, report = exact_page
    scene = embedded(text, "scene-data")
    items = scene["items"]
    links = [i["link"] for i in items if i["kind"] == "link"]
    assert links == [link.name for link in entry.device.links]
    # The worst pair (the one collision) is the highlighted link; the device is drawn at
    # its witness configuration.
    hit = next(r for r in report["results"] if r["verdict"] == "collision")
    assert scene["worst"] == report["results"].index(hit)
    for item in items:
        if item["kind"] == "link":
            assert item["highlight"] == (item["link"] == "arm_z")
            assert item["config"] == hit["witness"]["config"]
    # Swept volumes are listed and hidden at first.
    swept = [i for i in items if i["kind"] == "swept"]
    assert [i["link"] for i in swept] == links and not any(i["visible"] for i in swept)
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
    assert [(i["cable"], i["link"]) for i in witnesses if i["highlight"]] == [("8", "arm_z")]
    # At most report_witness_meshes witness links are drawn as meshes, the most severe.
    meshed = sorted(i["severity"] for i in witnesses if "vertices" in i)
    assert meshed == list(range(1, 8))


def test_legend_is_grouped_and_the_worst_pair_is_labelled(exact_page) -> None:
    _, text, _ = exact_page
    fig = embedded(text, "figure-data")
    entries = [(t["legendgroup"], t["name"]) for t in fig["data"] if t["showlegend"]]
    groups = [g for g, _ in entries]
    assert set(groups) == {"platform", "worst", "cables", "links", "witnesses", "swept"}
    assert len(entries) <= 14 and groups.count("cables") == 8
    labels = [t["text"][0] for t in fig["data"] if t["meta"]["part"] == "label"]
    assert labels == ["link arm_z", "cable 8"]
    worst = [t for t in fig["data"] if t["legendgroup"] == "worst"]
    assert all(
        (t.get("color") or t.get("line", {}).get("color") or t["textfont"]["color"]) == HIGHLIGHT
        for t in worst
        if t["meta"]["part"] in ("mesh", "cable", "label")
    )
    axes = fig["layout"]["scene"]
    assert axes["aspectmode"] == "cube" and axes["xaxis"]["autorange"] is False


def test_headline_and_table_name_the_worst_pair_in_mm_and_degrees(exact_page) -> None:
    _, text, report = exact_page
    hit = next(r for r in report["results"] if r["verdict"] == "collision")
    depth = hit["penetration"]["depth_m"] * 1e3
    clear_by = hit["penetration"]["clear_by_m"] * 1e3
    m = re.search(r'<div id="headline" class="verdict-collision">(.*?)</div>', text, re.S)
    assert m is not None
    head = html.unescape(m.group(1))
    assert f"cable 8 hits arm_z, penetrating {depth:.1f} mm" in head
    assert f"move it {clear_by:.1f} mm" in head
    x, y, z = (v * 1e3 for v in hit["witness"]["position_m"])
    assert f"x = {x:.1f} mm, y = {y:.1f} mm, z = {z:.1f} mm" in head.replace("-0.0 ", "0.0 ")
    assert "(Euler XYZ, intrinsic)" in head
    for name, value in hit["witness"]["config"].items():
        deg = f"{math.degrees(value):.1f}"
        assert f"{name} = {'0.0' if float(deg) == 0 else deg}°" in head
    assert re.search(r"(?<![\d.])-0(\.0+)?(?![\d.])", head) is None  # never -0
    # The table: most severe first, the clear pairs by ascending lower bound.
    body = re.search(r'<table id="verdicts">.*?<tbody>(.*?)</tbody>', text, re.S).group(1)
    rows = re.findall(r'<tr class="verdict-(\w+)">(.*?)</tr>', body, re.S)
    verdicts = [v for v, _ in rows]
    assert verdicts[0] == "collision" and verdicts.count("collision") == 1
    lowers = [float(re.findall(r"<td>(.*?)</td>", r)[5]) for v, r in rows if v == "clear"]
    assert lowers == sorted(lowers) and len(lowers) == 23
    first = re.findall(r"<td>(.*?)</td>", rows[0][1])
    assert first[1:3] == ["8", "arm_z"] and f"clear by {clear_by:.3f}" in first[8]


def test_report_records_the_inputs_collapsed_and_is_self_contained(inputs, exact_page) -> None:
    robot, workspace, entry = inputs
    _, text, _ = exact_page
    recorded = embedded(text, "inputs-data")
    assert recorded["robot"] == robot.to_dict()
    assert recorded["workspace"] == workspace.to_dict()
    assert [d["name"] for d in recorded["devices"]] == [entry.device.name]
    assert recorded["options"]["mode"] == "exact"
    assert {"python", "cablespan", "numpy", "plotly", "manifold3d"} <= set(recorded["versions"])
    assert "for looking at, not for" in text
    # Inputs in a <details>, compact (no line per number).
    m = re.search(
        r'<details id="inputs">\s*<summary>.*?</summary>\s*<pre id="inputs-text">(.*?)</pre>',
        text,
        re.S,
    )
    assert m is not None and m.group(1).count("\n") == 0
    assert json.loads(html.unescape(m.group(1))) == recorded
    # No external resource: no script, stylesheet or image loaded from anywhere.
    assert re.search(r"<(script|link|img)[^>]+(src|href)=\"(?!data:)", text) is None
    assert "Plotly.newPlot" in text and "DecompressionStream" in text
    packed = re.search(r'id="plotly-gzip">([A-Za-z0-9+/=]+)</script>', text).group(1)
    from plotly.offline import get_plotlyjs

    assert gzip.decompress(base64.b64decode(packed)).decode() == get_plotlyjs()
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
    # The headline names the contact with the smallest upper bound; its span is the
    # highlighted one.
    first = min(
        (r for r in report["results"] if r["verdict"] == "contact"), key=lambda r: r["upper_m"]
    )
    assert f"{first['link']} enters the span of cable {first['cable']}" in html.unescape(text)
    spans = [i for i in scene["items"] if i["kind"] == "span" and i["highlight"]]
    assert [i["cable"] for i in spans] == [first["cable"]]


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
