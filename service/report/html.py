"""The verification report: one self-contained HTML file that opens with no network.

plotly.js is embedded whole (plotly's offline bundle, ``plotly.offline.get_plotlyjs``),
gzip-compressed and base64-encoded: the page inflates it with the browser's own
``DecompressionStream`` (4.8 MB become 1.9 MB), with no CDN and no build step. The
clearance chart is the PNG of `cablespan.service.report.figures`, inlined.

The page holds, in order: the headline naming the worst pair
(`cablespan.service.report.headline`), the summary and notes (swept volumes not drawn
or simplified); the interactive 3D view (`cablespan.service.report.scene` drawn by
`cablespan.service.report.plot`; its metadata embedded as JSON in
``<script id="scene-data">``, the plotly figure in ``figure-data``); the clearance
chart; the pairs sorted by severity with what each verdict guarantees; the inputs
(robot, workspace, devices, options, library versions) needed to reproduce it,
collapsed. docs/designer.md §8.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import platform
from collections.abc import Sequence
from importlib import metadata
from typing import Any

import numpy as np
from cablespan.geometry.design.swept import SweptSet
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.service.report.figures import clearance_figure, spans_figure
from cablespan.service.report.headline import (
    by_severity,
    config_text,
    headline,
    number,
    pose_text,
    witness_config,
)
from cablespan.service.report.plot import figure
from cablespan.service.report.scene import (
    DisplayBudget,
    build_scene,
    coordinate_names_kinds,
    scene_json,
)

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


def _esc(value: Any) -> str:
    return html.escape(str(value))


def _mm(value: float) -> str:
    return number(float(value) * 1e3, 3)


def _plotly_gzip_base64() -> str:
    """plotly.js, gzip-compressed (mtime 0: the same bytes every time) and base64: the
    page decompresses it with the browser's ``DecompressionStream`` (no network), a
    quarter of the 4.8 MB bundle's size."""
    global _PLOTLY
    if _PLOTLY is None:
        from plotly.offline import get_plotlyjs

        raw = get_plotlyjs().encode("utf-8")
        _PLOTLY = base64.b64encode(gzip.compress(raw, compresslevel=6, mtime=0)).decode("ascii")
    return _PLOTLY


_PLOTLY: str | None = None


def _pair_cells(r: dict[str, Any], exact: bool, kinds: dict[str, dict[str, str]], euler: str):
    config = config_text(witness_config(r, exact), kinds.get(r["device"], {}))
    witness = f"{pose_text(r['witness'], euler)}; {config}" if exact else config
    pen = r.get("penetration")
    if pen:
        by = f"penetration {_mm(pen['depth_m'])}; clear by {_mm(pen['clear_by_m'])}"
    elif r["verdict"] == "clear":
        by = f"clear by ≥ {_mm(r['lower_m'] - r['margin_m'])}"
    else:
        by = ""
    return by, witness


def _verdict_table(report: dict[str, Any], kinds: dict[str, dict[str, str]], euler: str) -> str:
    """Every pair, the most severe first (`cablespan.service.report.headline`)."""
    exact = report.get("mode") == "exact"
    results = report["results"]
    multi = len({r["device"] for r in results}) > 1
    head = ["#", *(["device"] if multi else []), "cable", "link"]
    if exact:
        head.append("span verdict")
    head += ["verdict", "lower (mm)", "upper (mm)", "margin (mm)", "by how much (mm)", "nodes"]
    head.append("witness (platform pose; joints)" if exact else "witness (joints)")
    rows = []
    for n, k in enumerate(by_severity(results), start=1):
        r = results[k]
        by, witness = _pair_cells(r, exact, kinds, euler)
        cells = [n, *([r["device"]] if multi else []), r["cable"], r["link"]]
        if exact:
            cells.append(r["span_verdict"])
        cells += [
            r["verdict"],
            _mm(r["lower_m"]),
            _mm(r["upper_m"]),
            _mm(r["margin_m"]),
            by,
            r["nodes"],
            witness,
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
        f"{_mm(s['min_clearance_m'])} mm; verification {timing.get('total_s', 0.0):.2f} s"
    )
    if s.get("verdicts", {}).get("undecided"):
        text += f"; widest undecided interval {_mm(s.get('widest_undecided_m', 0.0))} mm"
    if s.get("time_limited"):
        text += (
            '; <b id="time-limited">time limited</b>: the time limit (a safety cap) cut '
            "the verification, so the results are partial and may differ on another "
            "machine or load"
        )
        if s.get("unreached_pairs"):
            text += f" ({int(s['unreached_pairs'])} pairs not reached)"
    return text


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.2rem 2rem; color: #202020; }
h1 { font-size: 1.4rem; } h2 { font-size: 1.1rem; margin-top: 2rem; }
#headline { border-left: 6px solid #2e7d32; background: #e8f5e9; padding: 0.5rem 1rem; }
#headline.verdict-collision { border-color: #c62828; background: #ffebee; }
#headline.verdict-contact { border-color: #ef6c00; background: #fff3e0; }
#headline.verdict-undecided, #headline.verdict-uncertified {
  border-color: #6d6d6d; background: #eeeeee; }
#headline p.title { font-size: 1.15rem; font-weight: 600; margin: 0.2rem 0; }
table { border-collapse: collapse; font-size: 0.82rem; }
td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: left; }
tr.verdict-collision td { background: #ffebee; } tr.verdict-contact td { background: #fff3e0; }
tr.verdict-undecided td { background: #eeeeee; }
pre { background: #f4f6f8; padding: 0.6rem; font-size: 0.78rem;
  white-space: pre-wrap; word-break: break-all; max-height: 24rem; overflow-y: auto; }
.note { background: #fffde7; border-left: 4px solid #fbc02d; padding: 0.4rem 0.8rem; }
img { max-width: 100%; }
"""

_LOADER = """
(async function () {
  var packed = document.getElementById("plotly-gzip").textContent;
  var bytes = Uint8Array.from(atob(packed), function (c) { return c.charCodeAt(0); });
  var stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
  var code = await new Response(stream).text();
  var tag = document.createElement("script");
  tag.textContent = code;
  document.head.appendChild(tag);
  var fig = JSON.parse(document.getElementById("figure-data").textContent);
  await Plotly.newPlot("%s", fig.data, fig.layout, {responsive: true, displaylogo: false});
  document.body.dataset.plotted = "yes";
})();
"""


def render_report(
    spans: SpanSet,
    devices: Sequence[tuple[str, Sweep]],
    report: dict[str, Any],
    inputs: dict[str, Any],
    swept: Sequence[SweptSet | None] | None = None,
    budget: DisplayBudget | None = None,
) -> str:
    """The report page of one verification.

    spans : the spans the verification used; devices : (device name, sweep) in report
    order; report : the verification JSON; inputs : the documents and options to record
    (``robot``, ``workspace``, ``devices``, ``options``, optionally ``command``);
    swept : per device, its `cablespan.geometry.design.swept.SweptSet` (None: not drawn).
    """
    scene = build_scene(spans, devices, report, swept, budget)
    fig = figure(scene, spans.robot.names)
    chart = base64.b64encode(clearance_figure(report)).decode("ascii")
    placed = [(i["link"], *i["mesh"]) for i in scene["items"] if i["kind"] == "link"]
    worst = scene["worst"]
    pair = None
    if worst is not None:
        pair = (report["results"][worst]["cable"], report["results"][worst]["link"])
    around = spans_figure(spans.to_dict(), spans.robot.platform_anchors, placed, pair)
    around_png = base64.b64encode(around).decode("ascii")
    recorded = {**inputs, "versions": versions()}
    title = {"robot": spans.robot.name, "devices": ", ".join(name for name, _ in devices)}
    kinds = {name: coordinate_names_kinds(sweep) for name, sweep in devices}
    euler = spans.robot.euler.sequence
    head = headline(report, kinds, euler)
    notes = [*scene["notes"], *report.get("notes", [])]
    notes_html = "".join(f"<li>{_esc(n)}</li>" for n in notes)
    swept_note = (
        "The 3D view is a picture: link meshes are decimated for display, spans are clipped "
        "to the box around the device (a piece of each span, not the span) and swept "
        "volumes (hidden at first, legend 'swept volumes') are for looking at, not for "
        "verdicts: the union of the hulls of each link at sampled configurations "
        "(geometry/design/swept.py), which can miss a sliver between samples. Every verdict "
        "comes from the certified computations on the full meshes, never from these."
    )
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>cablespan report: {_esc(title["robot"])} × {_esc(title["devices"])}</title>
<style>{_STYLE}</style>
</head>
<body>
<h1>cablespan verification report</h1>
<div id="headline" class="verdict-{_esc(head["verdict"])}">
<p class="title">{_esc(head["title"])}</p>
<p class="detail">{_esc(head["detail"])}</p>
</div>
<p id="summary">{_summary_text(report, title)}</p>
{f'<ul id="notes" class="note">{notes_html}</ul>' if notes else ""}
<h2>3D view (platform frame, metres)</h2>
<p>Drag to orbit, scroll to zoom. The worst pair is drawn in magenta and labelled: its
link and, in exact mode, its cable at the witness pose. Click a legend group (cable
spans, device, witnesses, swept volumes) to show or hide it. A witness draws the link
at the witness configuration and the nearest points (red: cable or span side, black:
link side).</p>
<p class="note">{_esc(swept_note)}</p>
<div id="{PLOT_ID}"></div>
<h2>The spans around the device (projections)</h2>
<img id="spans-chart" alt="spans around the device" src="data:image/png;base64,{around_png}">
<h2>Clearance per cable and link</h2>
<img id="clearance-chart" alt="clearance chart" src="data:image/png;base64,{chart}">
<h2>Pairs, the most severe first</h2>
{_guarantees(report)}
{_verdict_table(report, kinds, euler)}
<details id="inputs">
<summary>Inputs (to reproduce this report)</summary>
<pre id="inputs-text">{_esc(json.dumps(recorded, separators=(", ", ": "), allow_nan=False))}</pre>
</details>
{_json_script("inputs-data", recorded)}
{_json_script("scene-data", scene_json(scene))}
{_json_script("report-data", report)}
{_json_script("figure-data", fig)}
<script type="application/octet-stream" id="plotly-gzip">{_plotly_gzip_base64()}</script>
<script>{_LOADER % PLOT_ID}</script>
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
    span_set: SpanSet | None = None,
) -> str:
    """`render_report` of a verification: ``inp`` is the `cablespan.service.documents.VerifyInput`
    that produced ``report``. Recomputes the spans it used (deterministic) unless
    ``span_set`` gives them, builds every link's display-only swept volume within the
    budgets of ``swept_options`` and records the inputs and options.
    """
    from cablespan.geometry.design.swept import displayed_swept
    from cablespan.geometry.spans.span_set import compute_spans

    sp = inp.spans
    spans = span_set
    if spans is None:
        spans = compute_spans(sp.robot, sp.workspace, sp.method, sp.samples, sp.tolerances)
    swept = [displayed_swept(entry.sweep, swept_options) for entry in inp.devices]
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


# The pieces another page of the report package builds on
# (`cablespan.service.report.interference`).
STYLE = _STYLE
LOADER = _LOADER
escape = _esc
json_script = _json_script
plotly_gzip_base64 = _plotly_gzip_base64
