"""The 3D scene of a verification report, as plain JSON-able data (platform frame, metres).

Items, each ``{"kind", "name", "group", "visible", ...}``:

* ``platform``: the convex hull of the platform anchors (``vertices``, ``triangles``)
  and the anchors themselves (``points``);
* ``span``: one per cable, the span polyhedron's vertices and a fan triangulation of
  its faces, exactly as ``cablespan spans --json`` gives them;
* ``link``: one per device link, its mesh at the configuration of the pair with its
  smallest certified lower bound (``config``);
* ``swept``: one per link, the display-only swept volume of `cablespan.geometry.design.swept`;
* ``witness``: one per verified (cable, link) pair: the link at the witness
  configuration, the two nearest points (when the report gives them), and in exact
  mode the actual cable segment
  b_i → A_i(x) at the witness pose. Visible by default for collisions (exact mode) and
  contacts (span mode).

`cablespan.service.report.html` draws the items with plotly; the browser test compares the
drawn geometry with this data and with the spans JSON.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.service.report.figures import platform_outline

# Pairs drawn visibly from the start: the ones a designer must look at.
SHOWN_VERDICTS = ("collision", "contact")


def _mesh(vertices: np.ndarray, triangles: np.ndarray) -> dict[str, Any]:
    return {
        "vertices": np.asarray(vertices, dtype=np.float64).tolist(),
        "triangles": np.asarray(triangles, dtype=np.int64).tolist(),
    }


def _placed(sweep: Sweep, link: int, config: np.ndarray) -> np.ndarray:
    tf = sweep.link_transforms(np.asarray(config, dtype=np.float64)[None])[0, link]
    return sweep.device.links[link].vertices @ tf[:3, :3].T + tf[:3, 3]


def _platform_item(spans: SpanSet) -> dict[str, Any]:
    anchors = np.asarray(spans.robot.platform_anchors, dtype=np.float64)
    polys = platform_outline(anchors)
    vertices: list[list[float]] = []
    triangles: list[list[int]] = []
    for poly in polys:
        base = len(vertices)
        vertices.extend(np.asarray(poly).tolist())
        triangles.extend([base, base + j, base + j + 1] for j in range(1, len(poly) - 1))
    return {
        "kind": "platform",
        "name": "platform",
        "group": "platform",
        "visible": True,
        "vertices": vertices,
        "triangles": triangles,
        "points": anchors.tolist(),
    }


def build_scene(
    spans: SpanSet,
    devices: Sequence[tuple[str, Sweep]],
    report: dict[str, Any],
    swept: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """The scene of one verification.

    devices : (device name, sweep) in the report's order
    report : the verification JSON (span or exact mode) of these spans and devices
    swept : per device, a tuple of `cablespan.geometry.design.swept.SweptVolume` (or None to skip)
    """
    exact = report.get("mode") == "exact"
    items: list[dict[str, Any]] = [_platform_item(spans)]
    span_json = spans.to_dict()["spans"]
    for entry in span_json:
        faces = [f["vertices"] for f in entry["faces"]]
        tris = [[f[0], f[j], f[j + 1]] for f in faces for j in range(1, len(f) - 1)]
        items.append(
            {
                "kind": "span",
                "name": f"span {entry['cable']}",
                "group": "spans",
                "cable": entry["cable"],
                "visible": True,
                "vertices": entry["vertices"],
                "triangles": tris,
            }
        )
    by_device = {name: sweep for name, sweep in devices}
    robot = spans.robot
    cable_index = {name: i for i, name in enumerate(robot.names)}
    multi = len(by_device) > 1
    for d, (dev_name, sweep) in enumerate(devices):
        results = [r for r in report["results"] if r["device"] == dev_name]
        names = sweep.names
        for li, link in enumerate(sweep.device.links):
            mine = [r for r in results if r["link"] == link.name]
            label = f"{dev_name}: {link.name}" if multi else link.name
            if mine:
                worst = min(mine, key=lambda r: (r["lower_m"], r["upper_m"]))
                config = _config_of(worst, names, exact)
            else:
                config = 0.5 * (np.asarray(sweep.lower) + np.asarray(sweep.upper))
            items.append(
                {
                    "kind": "link",
                    "name": f"{label} at its closest pair's witness",
                    "group": "device",
                    "device": dev_name,
                    "link": link.name,
                    "visible": True,
                    "config": dict(zip(names, np.asarray(config).tolist(), strict=True)),
                    **_mesh(_placed(sweep, li, config), link.triangles),
                }
            )
            if swept is not None and swept[d] is not None:
                vol = swept[d][li]
                items.append(
                    {
                        "kind": "swept",
                        "name": f"{label} swept (display only)",
                        "group": "device",
                        "device": dev_name,
                        "link": link.name,
                        "visible": True,
                        "poses": vol.poses,
                        "volume_m3": vol.volume,
                        **_mesh(vol.vertices, vol.triangles),
                    }
                )
        for r in results:
            li = sweep.device.link_index[r["link"]]
            config = _config_of(r, names, exact)
            item: dict[str, Any] = {
                "kind": "witness",
                "name": f"witness {r['cable']} × {r['link']} ({r['verdict']})",
                "group": "witnesses",
                "device": dev_name,
                "cable": r["cable"],
                "link": r["link"],
                "verdict": r["verdict"],
                "visible": r["verdict"] in SHOWN_VERDICTS,
                "config": dict(zip(names, np.asarray(config).tolist(), strict=True)),
                **_mesh(_placed(sweep, li, config), sweep.device.links[li].triangles),
            }
            if exact:
                w = r["witness"]
                i = cable_index[r["cable"]]
                rot = robot.euler.matrices(np.asarray(w["angles_rad"], dtype=np.float64)[None])[0]
                a_platform = rot.T @ (robot.base_anchors[i] - np.asarray(w["position_m"]))
                item["cable_segment"] = [robot.platform_anchors[i].tolist(), a_platform.tolist()]
                item["nearest"] = [w["cable_point_platform"], w["link_point_platform"]]
                item["pose"] = {"position_m": w["position_m"], "angles_deg": w["angles_deg"]}
            elif r.get("nearest_span") is not None and r.get("nearest_link") is not None:
                item["nearest"] = [r["nearest_span"], r["nearest_link"]]
            items.append(item)
    return {"frame": "platform", "units": "m", "exact": exact, "items": items}


def _config_of(result: dict[str, Any], names: Sequence[str], exact: bool) -> np.ndarray:
    values = result["witness"]["config"] if exact else result["witness"]
    return np.array([float(values[n]) for n in names], dtype=np.float64)
