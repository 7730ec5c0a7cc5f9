"""The verification report: one self-contained HTML file that opens with no network.

plotly.js is embedded whole (plotly's offline bundle, ``plotly.offline.get_plotlyjs``):
the Python package pins it, it needs no build step or vendored npm tree, and its 3D
scene gives orbit, zoom and a legend whose entries toggle each cable's span, each link
and each witness. The clearance chart is the PNG of `cablespan.service.report.figures`, inlined.

The page holds, in order: the verdict summary; the interactive 3D scene
(`cablespan.service.report.scene`, also embedded as JSON in ``<script id="scene-data">``); the
clearance chart; the verdict table and what each verdict guarantees; the inputs
(robot, workspace, devices, options, library versions) needed to reproduce it.
"""

from __future__ import annotations

import base64
import html
import json
import platform
from collections.abc import Sequence
from importlib import metadata
from typing import Any

import numpy as np
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.service.report.figures import cable_colour, clearance_figure
from cablespan.service.report.scene import build_scene

PLOT_ID = "scene3d"
# Libraries whose versions the report records (the ones that shape its numbers).
VERSIONED = (
    "cablespan",
    "numpy",
    "scipy",
    "numba",
    "python-fcl",
    "trimesh",
    "manifold3d",
    "plotly",
    "matplotlib",
)
LINK_COLOUR = "#455a64"
SWEPT_COLOUR = "#90a4ae"
WITNESS_COLOUR = {
    "collision": "#c62828",
    "contact": "#ef6c00",
    "undecided": "#6d6d6d",
    "uncertified": "#8d6e63",
}

GUARANTEES_SPAN = {
    "clear": "lower > margin. No configuration of the link, at any pose of the continuous "
    "workspace, comes within the margin of the cable's span polyhedron, hence of the cable "
    "(with certified spans; sampled spans certify nothing).",
    "contact": "upper <= margin. The link enters the span grown by the margin at the "
    "witness configuration: a possible collision only, because the span is larger than "
    "the cable. Exact mode settles it.",
    "undecided": "The node or time budget ran out before the interval decided; [lower, "
    "upper] still brackets the minimum distance to the span.",
    "uncertified": "Sampled spans (--method sampled) only hold the cable at the grid's "
    "poses: a link outside them is not proven clear of the cable.",
}
GUARANTEES_EXACT = {
    "collision": "The actual cable comes within the margin of the link at the witness pose "
    "and configuration drawn in the 3D view: a real contact, reproducible by re-evaluating "
    "that pose.",
    "clear": "A certified lower bound of the true cable–link distance over the whole "
    "workspace and motion exceeds the margin. Never wrong; [lower, upper] brackets the true "
    "minimum and upper is attained at the witness.",
    "undecided": "The budget (nodes per pair or time) ran out; the bounds reached are "
    "reported and nothing is claimed.",
}


def versions() -> dict[str, str]:
    """Python and the versions of `VERSIONED` installed here."""
    out = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _json_script(element_id: str, data: Any) -> str:
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    text = text.replace("</", "<\\/")
    return f'<script type="application/json" id="{element_id}">{text}</script>'


def _mesh_trace(item: dict[str, Any], colour: str, opacity: float, index: int) -> dict:
    v = np.asarray(item["vertices"], dtype=np.float64).reshape(-1, 3)
    t = np.asarray(item["triangles"], dtype=np.int64).reshape(-1, 3)
    return {
        "type": "mesh3d",
        "name": item["name"],
        "x": v[:, 0].tolist(),
        "y": v[:, 1].tolist(),
        "z": v[:, 2].tolist(),
        "i": t[:, 0].tolist(),
        "j": t[:, 1].tolist(),
        "k": t[:, 2].tolist(),
        "color": colour,
        "opacity": opacity,
        "flatshading": True,
        "showlegend": True,
        "legendgroup": f"item{index}",
        "legendgrouptitle": {"text": ""},
        "visible": True if item["visible"] else "legendonly",
        "meta": {"item": index, "kind": item["kind"], "part": "mesh"},
        "hoverinfo": "name",
    }


def _line_trace(
    points: Sequence[Sequence[float]], name: str, colour: str, index: int, part: str, item: dict
) -> dict:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return {
        "type": "scatter3d",
        "mode": "lines+markers",
        "name": name,
        "x": p[:, 0].tolist(),
        "y": p[:, 1].tolist(),
        "z": p[:, 2].tolist(),
        "line": {"color": colour, "width": 6},
        "marker": {"size": 3, "color": colour},
        "showlegend": False,
        "legendgroup": f"item{index}",
        "visible": True if item["visible"] else "legendonly",
        "meta": {"item": index, "kind": item["kind"], "part": part},
        "hoverinfo": "name",
    }


def scene_traces(scene: dict[str, Any], cable_order: Sequence[str]) -> list[dict]:
    """Plotly traces of the scene's items; every trace's ``meta.item`` is its item's index."""
    colour_of = {name: cable_colour(i) for i, name in enumerate(cable_order)}
    traces: list[dict] = []
    for k, item in enumerate(scene["items"]):
        kind = item["kind"]
        if kind == "platform":
            traces.append(_mesh_trace(item, "#263238", 0.95, k))
            pts = item["points"]
            anchors = _line_trace(pts, "platform anchors", "#000000", k, "points", item)
            anchors["mode"] = "markers"
            traces.append(anchors)
        elif kind == "span":
            traces.append(_mesh_trace(item, colour_of[item["cable"]], 0.16, k))
        elif kind == "link":
            traces.append(_mesh_trace(item, LINK_COLOUR, 1.0, k))
        elif kind == "swept":
            traces.append(_mesh_trace(item, SWEPT_COLOUR, 0.28, k))
        elif kind == "witness":
            colour = WITNESS_COLOUR.get(item["verdict"], "#2e7d32")
            traces.append(_mesh_trace(item, colour, 0.85, k))
            if "cable_segment" in item:
                seg = _line_trace(
                    item["cable_segment"],
                    f"cable {item['cable']} at the witness pose",
                    colour_of[item["cable"]],
                    k,
                    "cable",
                    item,
                )
                traces.append(seg)
            if item.get("nearest") is not None:
                near = _line_trace(item["nearest"], "nearest points", "#000000", k, "nearest", item)
                near["marker"] = {"size": 5, "color": ["#d50000", "#000000"]}
                near["line"] = {"color": "#000000", "width": 3, "dash": "dot"}
                traces.append(near)
    return traces


def _bounds(items: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray] | None:
    pts = [np.asarray(i["vertices"], dtype=np.float64).reshape(-1, 3) for i in items]
    pts = [p for p in pts if p.size]
    if not pts:
        return None
    allp = np.concatenate(pts)
    return allp.min(axis=0), allp.max(axis=0)


def _view_buttons(scene: dict[str, Any]) -> list[dict]:
    """'whole scene' (every item) and 'device' (platform, links, swept volumes, cable
    segments) camera ranges, as plotly relayout buttons."""
    whole = {
        "scene.xaxis.autorange": True,
        "scene.yaxis.autorange": True,
        "scene.zaxis.autorange": True,
        "scene.aspectmode": "data",
    }
    near = [i for i in scene["items"] if i["kind"] in ("platform", "link", "swept")]
    box = _bounds(near)
    buttons = [{"label": "whole scene", "method": "relayout", "args": [whole]}]
    if box is not None:
        lo, hi = box
        centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.25 + 0.05
        device = {
            f"scene.{a}axis.range": [centre[k] - half, centre[k] + half]
            for k, a in enumerate("xyz")
        }
        device["scene.aspectmode"] = "cube"
        buttons.append({"label": "device close-up", "method": "relayout", "args": [device]})
    return buttons


def _figure(scene: dict[str, Any], cable_order: Sequence[str]) -> dict[str, Any]:
    axis = {"showbackground": True, "backgroundcolor": "#f4f6f8", "gridcolor": "#d0d4d8"}
    return {
        "data": scene_traces(scene, cable_order),
        "layout": {
            "height": 720,
            "margin": {"l": 0, "r": 0, "t": 30, "b": 0},
            "legend": {"groupclick": "toggleitem", "itemsizing": "constant", "font": {"size": 11}},
            "scene": {
                "aspectmode": "data",
                "xaxis": {**axis, "title": {"text": "x (m)"}},
                "yaxis": {**axis, "title": {"text": "y (m)"}},
                "zaxis": {**axis, "title": {"text": "z (m)"}},
                "camera": {"eye": {"x": 1.5, "y": -1.6, "z": 0.9}},
            },
            "updatemenus": [
                {
                    "type": "buttons",
                    "direction": "right",
                    "x": 0.0,
                    "y": 1.04,
                    "xanchor": "left",
                    "buttons": _view_buttons(scene),
                }
            ],
            "uirevision": "keep",
        },
    }


def _esc(value: Any) -> str:
    return html.escape(str(value))


def _mm(value: float) -> str:
    return f"{value * 1e3:.3f}"


def _witness_text(result: dict[str, Any], exact: bool) -> str:
    w = result["witness"]
    if exact:
        pos = ", ".join(f"{v * 1e3:.0f}" for v in w["position_m"])
        ang = ", ".join(f"{v:.2f}" for v in w["angles_deg"])
        config = " ".join(f"{k}={v:.4g}" for k, v in w["config"].items())
        return f"p=({pos}) mm θ=({ang})° {config}"
    return " ".join(f"{k}={v:.4g}" for k, v in w.items())


def _verdict_table(report: dict[str, Any]) -> str:
    exact = report.get("mode") == "exact"
    head = ["device", "cable", "link"]
    if exact:
        head.append("span verdict")
    head += ["verdict", "lower (mm)", "upper (mm)", "margin (mm)", "nodes", "witness"]
    rows = []
    for r in report["results"]:
        cells = [r["device"], r["cable"], r["link"]]
        if exact:
            cells.append(r["span_verdict"])
        cells += [
            r["verdict"],
            _mm(r["lower_m"]),
            _mm(r["upper_m"]),
            _mm(r["margin_m"]),
            r["nodes"],
            _witness_text(r, exact),
        ]
        tds = "".join(f"<td>{_esc(c)}</td>" for c in cells)
        rows.append(f'<tr class="verdict-{_esc(r["verdict"])}">{tds}</tr>')
    ths = "".join(f"<th>{_esc(h)}</th>" for h in head)
    return (
        f'<table id="verdicts"><thead><tr>{ths}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
    )


def _guarantees(report: dict[str, Any]) -> str:
    exact = report.get("mode") == "exact"
    table = GUARANTEES_EXACT if exact else GUARANTEES_SPAN
    counts = report["summary"]["verdicts"]
    shown = [v for v in table if v in counts or v != "uncertified"]
    items = "".join(
        f"<li><b>{_esc(v)}</b> ({counts.get(v, 0)}): {_esc(table[v])}</li>" for v in shown
    )
    return f'<ul id="guarantees">{items}</ul>'


def _summary_text(report: dict[str, Any], title: dict[str, Any]) -> str:
    s = report["summary"]
    counts = ", ".join(f"{n} {v}" for v, n in s["verdicts"].items())
    timing = report.get("timing", {})
    mode = "exact" if report.get("mode") == "exact" else "span"
    text = (
        f"robot {_esc(title.get('robot', ''))}; device(s) {_esc(title.get('devices', ''))}; "
        f"{mode} mode; verdicts: {_esc(counts)}; minimum clearance "
        f"{_mm(s['min_clearance_m'])} mm; total {timing.get('total_s', 0.0):.2f} s"
    )
    if s.get("verdicts", {}).get("undecided"):
        text += f"; widest undecided interval {_mm(s.get('widest_undecided_m', 0.0))} mm"
    if s.get("time_limited"):
        text += (
            '; <b id="time-limited">time limited</b>: the time limit (a safety cap) cut '
            "the verification, so the results are partial and may differ on another "
            "machine or load"
        )
    return text


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.2rem 2rem; color: #202020; }
h1 { font-size: 1.4rem; } h2 { font-size: 1.1rem; margin-top: 2rem; }
table { border-collapse: collapse; font-size: 0.82rem; }
td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: left; }
tr.verdict-collision td { background: #ffebee; } tr.verdict-contact td { background: #fff3e0; }
tr.verdict-undecided td { background: #eeeeee; }
pre { background: #f4f6f8; padding: 0.6rem; overflow-x: auto; font-size: 0.78rem; }
.note { background: #fffde7; border-left: 4px solid #fbc02d; padding: 0.4rem 0.8rem; }
img { max-width: 100%; }
"""


def render_report(
    spans: SpanSet,
    devices: Sequence[tuple[str, Sweep]],
    report: dict[str, Any],
    inputs: dict[str, Any],
    swept: Sequence[Any] | None = None,
) -> str:
    """The report page of one verification.

    spans : the spans the verification used; devices : (device name, sweep) in report
    order; report : the verification JSON; inputs : the documents and options to record
    (``robot``, ``workspace``, ``devices``, ``options``, optionally ``command``);
    swept : per device, its `cablespan.geometry.design.swept.SweptVolume` tuple (None: not drawn).
    """
    from plotly.offline import get_plotlyjs

    scene = build_scene(spans, devices, report, swept)
    figure = _figure(scene, spans.robot.names)
    chart = base64.b64encode(clearance_figure(report)).decode("ascii")
    recorded = {**inputs, "versions": versions()}
    title = {"robot": spans.robot.name, "devices": ", ".join(name for name, _ in devices)}
    swept_note = (
        "Swept volumes (grey, translucent) are for looking at, not for verdicts: the union "
        "of the hulls of each link at successive sampled configurations "
        "(geometry/design/swept.py), which can miss a sliver between samples. Every verdict "
        "comes from the certified computations, never from these meshes."
    )
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>cablespan report: {_esc(title["robot"])} × {_esc(title["devices"])}</title>
<style>{_STYLE}</style>
<script>{get_plotlyjs()}</script>
</head>
<body>
<h1>cablespan verification report</h1>
<p id="summary">{_summary_text(report, title)}</p>
<h2>3D view (platform frame, metres)</h2>
<p>Drag to orbit, scroll to zoom. Click a legend entry to show or hide one cable's span,
one link, its swept volume or one witness; the buttons switch between the whole scene and
a close-up of the device. Witnesses of collisions and contacts are shown from the start,
the others are listed in the legend. A witness draws the link at the witness configuration,
the nearest points (red: cable or span side, black: link side) and, in exact mode, the
actual cable at the witness pose.</p>
<p class="note">{_esc(swept_note)}</p>
<div id="{PLOT_ID}"></div>
<h2>Clearance per cable and link</h2>
<img id="clearance-chart" alt="clearance chart" src="data:image/png;base64,{chart}">
<h2>Verdicts</h2>
{_guarantees(report)}
{_verdict_table(report)}
<h2>Inputs (to reproduce this report)</h2>
<pre id="inputs-text">{_esc(json.dumps(recorded, indent=2, allow_nan=False))}</pre>
{_json_script("inputs-data", recorded)}
{_json_script("scene-data", scene)}
{_json_script("report-data", report)}
{_json_script("figure-data", figure)}
<script>
(function () {{
  var fig = JSON.parse(document.getElementById("figure-data").textContent);
  Plotly.newPlot("{PLOT_ID}", fig.data, fig.layout,
                 {{responsive: true, displaylogo: false}});
}})();
</script>
</body>
</html>
"""


def device_summary(device: Any) -> dict[str, Any]:
    """A device as recorded in the report: links with mesh sizes and content hashes
    (SHA-256 of the float64 vertices and int64 triangles, metres), joints with ranges."""
    import hashlib

    def digest(link: Any) -> str:
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(link.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(link.triangles, dtype=np.int64).tobytes())
        return h.hexdigest()

    return {
        "name": device.name,
        "units": device.units,
        "links": [
            {
                "name": link.name,
                "vertices": int(link.vertices.shape[0]),
                "triangles": int(link.triangles.shape[0]),
                "convex": bool(link.convex),
                "sha256": digest(link),
            }
            for link in device.links
        ],
        "joints": [
            {
                "name": j.name,
                "type": j.kind,
                "parent": j.parent,
                "child": j.child,
                "lower": float(j.lower),
                "upper": float(j.upper),
            }
            for j in device.joints
        ],
    }


def verification_page(
    inp: Any,
    report: dict[str, Any],
    command: str | None = None,
    swept_options: Any = None,
) -> str:
    """`render_report` of a verification: ``inp`` is the `cablespan.service.documents.VerifyInput`
    that produced ``report``. Recomputes the spans it used (deterministic), builds every
    link's display-only swept volume and records the inputs and options.
    """
    from cablespan.geometry.design.swept import swept_volumes
    from cablespan.geometry.spans.span_set import compute_spans

    sp = inp.spans
    spans = compute_spans(sp.robot, sp.workspace, sp.method, sp.samples, sp.tolerances)
    swept = [swept_volumes(entry.sweep, swept_options) for entry in inp.devices]
    options = {
        "mode": inp.mode,
        "clearance": inp.clearance,
        "tolerance_m": inp.options.tolerance_m,
        "safety_margin_m": inp.options.safety_margin_m,
        "max_nodes": inp.options.max_nodes,
        "exact_max_nodes": inp.exact_max_nodes,
        "time_limit_s": inp.options.time_limit_s,
        "method": sp.method,
        "samples": sp.samples,
        "span_tolerance_m": sp.tolerances.enclosure_m,
    }
    inputs: dict[str, Any] = {
        "robot": sp.robot.to_dict(),
        "workspace": sp.workspace.to_dict(),
        "devices": [device_summary(entry.device) for entry in inp.devices],
        "options": options,
    }
    if command:
        inputs["command"] = command
    return render_report(
        spans, [(e.device.name, e.sweep) for e in inp.devices], report, inputs, swept
    )


def embedded_json(page: str, element_id: str) -> Any:
    """The JSON of a report page's ``<script type="application/json" id=element_id>``
    (``scene-data``, ``report-data``, ``inputs-data``, ``figure-data``)."""
    import re

    m = re.search(rf'<script type="application/json" id="{element_id}">(.*?)</script>', page, re.S)
    if m is None:
        raise ValueError(f"the report has no {element_id!r} element")
    return json.loads(m.group(1).replace("<\\/", "</"))
