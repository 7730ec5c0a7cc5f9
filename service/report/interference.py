"""The HTML page of an interference report (docs/interference.md §10): every check's
pairs in one table (the collisions and undecided first), and a 3D view in the base
frame of the robot's cables at the workspace's centre pose, the obstacles, and each
non-clear pair (else each check's closest pair) highlighted at its witness pose: the
cables there and the segment between its two nearest points.

The view is a picture (coordinates rounded to a micrometre); every verdict comes from
the certified computations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from cablespan.geometry.interference.environment import Environment
from cablespan.geometry.interference.meshes import MeshObstacle, box_mesh
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.robot import Robot
from cablespan.service.report.figures import HIGHLIGHT, cable_colour
from cablespan.service.report.html import (
    LOADER,
    PLOT_ID,
    STYLE,
    escape,
    json_script,
    plotly_gzip_base64,
)

OBSTACLE_COLOUR = "#8d6e63"
BODY_COLOUR = "#263238"
_DECIMALS = 6
_ORDER = {"collision": 0, "undecided": 1, "clear": 2}


def rounded(points: np.ndarray) -> dict[str, list[float]]:
    p = np.round(np.asarray(points, dtype=float).reshape(-1, 3), _DECIMALS)
    return {"x": p[:, 0].tolist(), "y": p[:, 1].tolist(), "z": p[:, 2].tolist()}


def mesh_trace(name: str, vertices: np.ndarray, faces: np.ndarray, colour: str, group: str):
    return {
        "type": "mesh3d",
        **rounded(vertices),
        "i": faces[:, 0].tolist(),
        "j": faces[:, 1].tolist(),
        "k": faces[:, 2].tolist(),
        "color": colour,
        "opacity": 0.35,
        "name": name,
        "legendgroup": group,
        "showlegend": True,
    }


def cable_traces(robot: Robot, position, angles, group: str, width: float, colour=None, show=True):
    rot = robot.euler.matrices(np.asarray(angles, dtype=float)[None])[0]
    tips = np.asarray(position, dtype=float) + robot.platform_anchors @ rot.T
    out = []
    for i, name in enumerate(robot.names):
        out.append(
            {
                "type": "scatter3d",
                "mode": "lines",
                **rounded(np.stack([robot.base_anchors[i], tips[i]])),
                "line": {"color": colour or cable_colour(i), "width": width},
                "name": f"cable {name}",
                "legendgroup": group,
                "showlegend": show and i == 0,
            }
        )
    return out, rot


def highlighted(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The pairs drawn highlighted: every collision and undecided pair, else each check's
    closest pair."""
    out = []
    for check in report["checks"]:
        bad = [p for p in check["pairs"] if p["verdict"] != "clear"]
        if not bad and check["pairs"]:
            bad = [min(check["pairs"], key=lambda p: p["lower_m"])]
        out.extend(bad)
    return out


def obstacle_traces(environment: Environment, colour: str, group: str, only=None, show=True):
    """The obstacles (boxes and meshes as meshes, capsules as thick lines); ``only``: the
    one of that name."""
    out = []
    for k, name in enumerate(environment.names):
        if only is not None and name != only:
            continue
        if environment.kinds[k] == "box":
            m = box_mesh(name, environment.lo[k], environment.hi[k])
            out.append(mesh_trace(name, m.vertices, m.faces, colour, group))
        else:
            out.append(
                {
                    "type": "scatter3d",
                    "mode": "lines",
                    **rounded(np.stack([environment.lo[k], environment.hi[k]])),
                    "line": {"color": colour, "width": 12},
                    "name": name,
                    "legendgroup": group,
                    "showlegend": True,
                }
            )
    for m in environment.meshes:
        if only is None or m.name == only:
            out.append(mesh_trace(m.name, m.vertices, m.faces, colour, group))
    for trace in out:
        trace["showlegend"] = show
    return out


def _link_trace(device: Device, name: str, joints: dict, pose, group: str):
    """Link ``name`` of the device at the witness joints and pose (base frame)."""
    names = [lk.name for lk in device.links]
    if name not in names:
        return []
    ell = names.index(name)
    q = np.array([[float(joints.get(device.joints[j].name, 0.0)) for j in device.moving]])
    tfl = device.link_transforms(q.reshape(1, len(device.moving)))[0, ell]
    link = device.links[ell]
    position, rot = pose
    v = (np.asarray(link.vertices) @ tfl[:3, :3].T + tfl[:3, 3]) @ rot.T + position
    trace = mesh_trace(f"link {name}", v, np.asarray(link.triangles), HIGHLIGHT, group)
    trace["showlegend"] = False
    trace["opacity"] = 0.6
    return [trace]


def pair_traces(
    pair: dict[str, Any],
    robot: Robot,
    group: str,
    environment: Environment | None = None,
    platform_body: MeshObstacle | None = None,
    device: Device | None = None,
) -> list[dict[str, Any]]:
    """One pair highlighted at its witness (pose, joints): every cable there thin, the
    pair's own cables thick, its obstacle, platform body or device link in the highlight
    colour, and the segment between its nearest points (red, with the first point red
    and the second black)."""
    w = pair["witness"]
    label = f"{pair['check']}: {pair['first']} × {pair['second']} ({pair['verdict']})"
    angles = np.deg2rad(w["angles_deg"])
    traces, rot = cable_traces(robot, w["position_m"], angles, group, 2, HIGHLIGHT, False)
    position = np.asarray(w["position_m"], dtype=float)
    check, first, second = pair["check"], pair["first"], pair["second"]
    cables = [n for n in (first, second) if n in robot.names and check != "device-environment"]
    tips = position + robot.platform_anchors @ rot.T
    for name in cables:
        i = robot.names.index(name)
        traces.append(
            {
                "type": "scatter3d",
                "mode": "lines",
                **rounded(np.stack([robot.base_anchors[i], tips[i]])),
                "line": {"color": HIGHLIGHT, "width": 9},
                "name": f"cable {name}",
                "legendgroup": group,
                "showlegend": False,
            }
        )
    if check in ("environment", "device-environment") and environment is not None:
        traces.extend(obstacle_traces(environment, HIGHLIGHT, group, second, False))
    body_name = None if platform_body is None else platform_body.name
    if platform_body is not None and body_name in (first, second) and check != "environment":
        v = position + platform_body.vertices @ rot.T
        body = mesh_trace(body_name, v, platform_body.faces, HIGHLIGHT, group)
        body["showlegend"] = False
        traces.append(body)
    if device is not None and check in ("cable-link", "device-environment"):
        link = second if check == "cable-link" else first
        traces.extend(_link_trace(device, link, w.get("joints") or {}, (position, rot), group))
    traces.append(
        {
            "type": "scatter3d",
            "mode": "lines+markers",
            **rounded(np.stack([w["first_base"], w["second_base"]])),
            "line": {"color": "#d32f2f", "width": 8},
            "marker": {"size": 4, "color": ["#d32f2f", "#000000"]},
            "name": label,
            "legendgroup": group,
            "showlegend": True,
        }
    )
    return traces


def figure_layout() -> dict[str, Any]:
    return {
        "height": 720,
        "margin": {"l": 0, "r": 0, "t": 10, "b": 0},
        "legend": {"groupclick": "togglegroup", "font": {"size": 11}},
        "scene": {"aspectmode": "data"},
    }


def interference_figure(
    report: dict[str, Any],
    robot: Robot,
    environment: Environment | None = None,
    platform_body: MeshObstacle | None = None,
    device: Device | None = None,
) -> dict[str, Any]:
    """The plotly figure (``data``, ``layout``) of the report's scene."""
    ws = report["workspace"]
    centre = 0.5 * (np.array(ws["position"]["min"]) + np.array(ws["position"]["max"]))
    angles = np.deg2rad(
        0.5 * (np.array(ws["orientation"]["min"]) + np.array(ws["orientation"]["max"]))
    )
    data, rot = cable_traces(robot, centre, angles, "cables", 3)
    if platform_body is not None:
        v = centre + platform_body.vertices @ rot.T
        data.append(mesh_trace("platform body", v, platform_body.faces, BODY_COLOUR, "body"))
    if environment is not None:
        data.extend(obstacle_traces(environment, OBSTACLE_COLOUR, "obstacles"))
    for n, pair in enumerate(highlighted(report)):
        data.extend(pair_traces(pair, robot, f"pair {n}", environment, platform_body, device))
    return {"data": data, "layout": figure_layout()}


def pair_rows(report: dict[str, Any], with_time: bool = False) -> str:
    """The table rows of every pair, collisions and undecided first."""
    rows = []
    pairs = [p for check in report["checks"] for p in check["pairs"]]
    for p in sorted(pairs, key=lambda p: (_ORDER[p["verdict"]], p["lower_m"])):
        time_cell = f"<td>{p['witness']['time_s']:.4f}</td>" if with_time else ""
        rows.append(
            f'<tr class="verdict-{escape(p["verdict"])}"><td>{escape(p["check"])}</td>'
            f"<td>{escape(p['first'])}</td><td>{escape(p['second'])}</td>"
            f"<td>{escape(p['verdict'])}</td><td>{p['lower_m'] * 1000:.2f}</td>"
            f"<td>{p['upper_m'] * 1000:.2f}</td>{time_cell}<td>{p['nodes']}</td></tr>"
        )
    return "".join(rows)


def interference_page(
    report: dict[str, Any],
    robot: Robot,
    environment: Environment | None = None,
    platform_body: MeshObstacle | None = None,
    device: Device | None = None,
) -> str:
    """The HTML page of ``report`` (the JSON of ``POST /v1/interference``)."""
    fig = interference_figure(report, robot, environment, platform_body, device)
    rows = pair_rows(report)
    counts = "; ".join(
        f"{c['check']}: " + ", ".join(f"{n} {v}" for v, n in c["counts"].items())
        for c in report["checks"]
    )
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>cablespan interference: {escape(report["robot"])}</title>
<style>{STYLE}</style>
</head>
<body>
<h1>cablespan interference report</h1>
<div id="headline" class="verdict-{escape(report["verdict"])}">
<p class="title">{escape(report["robot"])}: {escape(report["verdict"])}</p>
<p class="detail">{escape(counts)}</p>
</div>
<h2>3D view (base frame, metres)</h2>
<p>The cables at the workspace's centre pose, the obstacles and the platform's body; each
collision or undecided pair (else each check's closest pair) in magenta at its witness
pose (its cables thick, its obstacle, platform body or device link in magenta), the
segment between its nearest points in red. Click a legend entry to hide it.</p>
<div id="{PLOT_ID}"></div>
<h2>Pairs, collisions and undecided first (clearances in mm)</h2>
<table id="pairs"><tr><th>check</th><th>first</th><th>second</th><th>verdict</th>
<th>lower</th><th>upper</th><th>nodes</th></tr>
{rows}
</table>
{json_script("report-data", report)}
{json_script("figure-data", fig)}
<script type="application/octet-stream" id="plotly-gzip">{plotly_gzip_base64()}</script>
<script>{LOADER % PLOT_ID}</script>
</body>
</html>
"""


__all__ = [
    "figure_layout",
    "highlighted",
    "interference_figure",
    "interference_page",
    "pair_rows",
    "pair_traces",
]
