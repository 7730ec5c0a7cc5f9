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


def _r(points: np.ndarray) -> dict[str, list[float]]:
    p = np.round(np.asarray(points, dtype=float).reshape(-1, 3), _DECIMALS)
    return {"x": p[:, 0].tolist(), "y": p[:, 1].tolist(), "z": p[:, 2].tolist()}


def _mesh_trace(name: str, vertices: np.ndarray, faces: np.ndarray, colour: str, group: str):
    return {
        "type": "mesh3d",
        **_r(vertices),
        "i": faces[:, 0].tolist(),
        "j": faces[:, 1].tolist(),
        "k": faces[:, 2].tolist(),
        "color": colour,
        "opacity": 0.35,
        "name": name,
        "legendgroup": group,
        "showlegend": True,
    }


def _cables(robot: Robot, position, angles, group: str, width: float, colour=None, show=True):
    rot = robot.euler.matrices(np.asarray(angles, dtype=float)[None])[0]
    tips = np.asarray(position, dtype=float) + robot.platform_anchors @ rot.T
    out = []
    for i, name in enumerate(robot.names):
        out.append(
            {
                "type": "scatter3d",
                "mode": "lines",
                **_r(np.stack([robot.base_anchors[i], tips[i]])),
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


def interference_figure(
    report: dict[str, Any],
    robot: Robot,
    environment: Environment | None = None,
    platform_body: MeshObstacle | None = None,
) -> dict[str, Any]:
    """The plotly figure (``data``, ``layout``) of the report's scene."""
    ws = report["workspace"]
    centre = 0.5 * (np.array(ws["position"]["min"]) + np.array(ws["position"]["max"]))
    angles = np.deg2rad(
        0.5 * (np.array(ws["orientation"]["min"]) + np.array(ws["orientation"]["max"]))
    )
    data, rot = _cables(robot, centre, angles, "cables", 3)
    if platform_body is not None:
        v = centre + platform_body.vertices @ rot.T
        data.append(_mesh_trace("platform body", v, platform_body.faces, BODY_COLOUR, "body"))
    if environment is not None:
        for k, name in enumerate(environment.names):
            if environment.kinds[k] == "box":
                m = box_mesh(name, environment.lo[k], environment.hi[k])
                data.append(_mesh_trace(name, m.vertices, m.faces, OBSTACLE_COLOUR, "obstacles"))
            else:
                data.append(
                    {
                        "type": "scatter3d",
                        "mode": "lines",
                        **_r(np.stack([environment.lo[k], environment.hi[k]])),
                        "line": {"color": OBSTACLE_COLOUR, "width": 12},
                        "name": name,
                        "legendgroup": "obstacles",
                        "showlegend": True,
                    }
                )
        for m in environment.meshes:
            data.append(_mesh_trace(m.name, m.vertices, m.faces, OBSTACLE_COLOUR, "obstacles"))
    for n, pair in enumerate(highlighted(report)):
        w = pair["witness"]
        group = f"pair {n}"
        label = f"{pair['check']}: {pair['first']} × {pair['second']} ({pair['verdict']})"
        traces, _ = _cables(
            robot, w["position_m"], np.deg2rad(w["angles_deg"]), group, 2, HIGHLIGHT, False
        )
        data.extend(traces)
        data.append(
            {
                "type": "scatter3d",
                "mode": "lines+markers",
                **_r(np.stack([w["first_base"], w["second_base"]])),
                "line": {"color": "#d32f2f", "width": 8},
                "marker": {"size": 4, "color": ["#d32f2f", "#000000"]},
                "name": label,
                "legendgroup": group,
                "showlegend": True,
            }
        )
    return {
        "data": data,
        "layout": {
            "height": 720,
            "margin": {"l": 0, "r": 0, "t": 10, "b": 0},
            "legend": {"groupclick": "togglegroup", "font": {"size": 11}},
            "scene": {"aspectmode": "data"},
        },
    }


def interference_page(
    report: dict[str, Any],
    robot: Robot,
    environment: Environment | None = None,
    platform_body: MeshObstacle | None = None,
) -> str:
    """The HTML page of ``report`` (the JSON of ``POST /v1/interference``)."""
    fig = interference_figure(report, robot, environment, platform_body)
    rows = []
    pairs = [p for check in report["checks"] for p in check["pairs"]]
    for p in sorted(pairs, key=lambda p: (_ORDER[p["verdict"]], p["lower_m"])):
        rows.append(
            f'<tr class="verdict-{escape(p["verdict"])}"><td>{escape(p["check"])}</td>'
            f"<td>{escape(p['first'])}</td><td>{escape(p['second'])}</td>"
            f"<td>{escape(p['verdict'])}</td><td>{p['lower_m'] * 1000:.2f}</td>"
            f"<td>{p['upper_m'] * 1000:.2f}</td><td>{p['nodes']}</td></tr>"
        )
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
pose, the segment between its nearest points in red. Click a legend entry to hide it.</p>
<div id="{PLOT_ID}"></div>
<h2>Pairs, collisions and undecided first (clearances in mm)</h2>
<table id="pairs"><tr><th>check</th><th>first</th><th>second</th><th>verdict</th>
<th>lower</th><th>upper</th><th>nodes</th></tr>
{"".join(rows)}
</table>
{json_script("report-data", report)}
{json_script("figure-data", fig)}
<script type="application/octet-stream" id="plotly-gzip">{plotly_gzip_base64()}</script>
<script>{LOADER % PLOT_ID}</script>
</body>
</html>
"""


__all__ = ["highlighted", "interference_figure", "interference_page"]
