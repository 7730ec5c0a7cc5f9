"""The HTML page of a trajectory report (docs/trajectories.md §6): every check's pairs
in one table with their witness times (the collisions and undecided first), and a 3D
view in the base frame of the platform's path as interpolated, the cables at the first
waypoint, the obstacles and the platform's body, and each non-clear pair (else each
check's closest pair) highlighted at its witness time: the cables there (the pair's
own thick), its obstacle, platform body or device link, and the segment between its
two nearest points.

The view is a picture (coordinates rounded to a micrometre); every verdict comes from
the certified computations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from cablespan.service.report.html import (
    LOADER,
    PLOT_ID,
    STYLE,
    escape,
    json_script,
    plotly_gzip_base64,
)
from cablespan.service.report.interference import (
    BODY_COLOUR,
    OBSTACLE_COLOUR,
    cable_traces,
    figure_layout,
    highlighted,
    mesh_trace,
    obstacle_traces,
    pair_rows,
    pair_traces,
    rounded,
)

# Times at which the path is drawn (a picture: the checks cover it continuously).
PATH_SAMPLES = 1500


def trajectory_figure(report: dict[str, Any], inp: Any) -> dict[str, Any]:
    """The plotly figure (``data``, ``layout``) of a trajectory report's scene;
    ``inp`` is its `cablespan.service.trajectory.TrajectoryInput`."""
    tr, robot = inp.trajectory, inp.robot
    times = np.unique(
        np.concatenate([tr.times, np.linspace(tr.times[0], tr.times[-1], PATH_SAMPLES)])
    )
    positions, rotations = tr.poses(times)
    data = [
        {
            "type": "scatter3d",
            "mode": "lines",
            **rounded(positions),
            "line": {"color": "#1565c0", "width": 4},
            "name": "platform path",
            "legendgroup": "path",
            "showlegend": True,
        }
    ]
    start_angles = tr.angles(rotations[:1])[0]
    cables, rot = cable_traces(robot, positions[0], start_angles, "cables", 3)
    data.extend(cables)
    if inp.platform_body is not None:
        v = positions[0] + inp.platform_body.vertices @ rot.T
        data.append(mesh_trace("platform body", v, inp.platform_body.faces, BODY_COLOUR, "body"))
    if inp.environment is not None:
        data.extend(obstacle_traces(inp.environment, OBSTACLE_COLOUR, "obstacles"))
    for n, pair in enumerate(highlighted(report)):
        data.extend(
            pair_traces(pair, robot, f"pair {n}", inp.environment, inp.platform_body, inp.device)
        )
    return {"data": data, "layout": figure_layout()}


def trajectory_page(report: dict[str, Any], inp: Any) -> str:
    """The HTML page of ``report`` (the JSON of ``POST /v1/trajectory``)."""
    fig = trajectory_figure(report, inp)
    counts = "; ".join(
        f"{c['check']}: " + ", ".join(f"{n} {v}" for v, n in c["counts"].items())
        for c in report["checks"]
    )
    tr = report["trajectory"]
    span = (
        f"{tr['waypoints']} waypoints, {tr['joint_keyframes']} joint keyframes, "
        f"t = {tr['start_s']:g} .. {tr['end_s']:g} s"
    )
    device = "" if report.get("device") is None else f", device {report['device']}"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>cablespan trajectory: {escape(report["robot"])}</title>
<style>{STYLE}</style>
</head>
<body>
<h1>cablespan trajectory report</h1>
<div id="headline" class="verdict-{escape(report["verdict"])}">
<p class="title">{escape(report["robot"])}{escape(device)}: {escape(report["verdict"])}</p>
<p class="detail">{escape(span)}</p>
<p class="detail">{escape(counts)}</p>
</div>
<h2>3D view (base frame, metres)</h2>
<p>The platform's path as interpolated (blue), the cables at the first waypoint, the
obstacles and the platform's body; each collision or undecided pair (else each check's
closest pair) in magenta at its witness time (its cables thick, its obstacle, platform
body or device link in magenta), the segment between its nearest points in red. The
verdicts hold between the waypoints, not only at them. Click a legend entry to hide it.</p>
<div id="{PLOT_ID}"></div>
<h2>Pairs, collisions and undecided first (clearances in mm, witness time in s)</h2>
<table id="pairs"><tr><th>check</th><th>first</th><th>second</th><th>verdict</th>
<th>lower</th><th>upper</th><th>time</th><th>nodes</th></tr>
{pair_rows(report, with_time=True)}
</table>
{json_script("report-data", report)}
{json_script("figure-data", fig)}
<script type="application/octet-stream" id="plotly-gzip">{plotly_gzip_base64()}</script>
<script>{LOADER % PLOT_ID}</script>
</body>
</html>
"""


__all__ = ["trajectory_figure", "trajectory_page"]
