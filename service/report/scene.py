"""The 3D scene of a verification report (platform frame, metres), display only.

`build_scene` gives ``{"frame", "units", "exact", "box", "worst", "notes", "items"}``.
``box`` (``min``, ``max``) frames the view: the bounding box of the device at the
worst pair's witness, grown by ``report_frame_margin`` and ``report_frame_pad_m``
(geometry/limits.py) and made a cube. ``worst`` is the index in ``report["results"]``
of the most severe pair (`cablespan.service.report.headline`). Items, each
``{"kind", "name", "group", "visible", ...}`` and, when drawn as a mesh, ``mesh``
(vertices (V, 3), triangles (T, 3) numpy arrays; `scene_json` drops them and keeps
their sizes):

* ``platform``: the hull of the platform anchors and the anchors (``points``);
* ``span``: one per cable, the span polyhedron clipped to ``box`` (``clipped``: a
  piece of the span, never the span; no mesh when the span misses the box);
* ``link``: one per device link, at the configuration of its device's most severe
  pair, decimated for display (``report_link_triangles``); ``highlight`` marks the
  worst pair's link;
* ``swept``: one per link whose display-only swept volume was built (hidden at
  first); the links left out are named in ``notes``;
* ``witness``: one per verified pair in report order: its configuration, nearest
  points and, in exact mode, the actual cable segment b_i → A_i(x) and pose. The
  ``report_witness_meshes`` most severe pairs carry the link's mesh at the witness;
  collisions (exact mode) and contacts (span mode) are visible from the start.

`cablespan.service.report.html` draws the items with plotly. Nothing here feeds a
verdict: the decimated links and clipped spans are pictures (docs/designer.md §8).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.design.swept import SweptSet, coordinate_kinds
from cablespan.geometry.limits import default
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.spans.span_set import SpanSet
from cablespan.service.report.display import (
    clipped_polyhedron,
    clipped_segment,
    decimated,
    framing_box,
)
from cablespan.service.report.figures import platform_outline
from cablespan.service.report.headline import by_severity, witness_config

# Pairs drawn visibly from the start: the ones a designer must look at.
SHOWN_VERDICTS = ("collision", "contact")


@dataclass(frozen=True)
class DisplayBudget:
    """Display-only sizes of the report's 3D view (geometry/limits.py ``report_*``)."""

    link_triangles: int = default("report_link_triangles")
    witness_meshes: int = default("report_witness_meshes")
    frame_margin: float = default("report_frame_margin")
    frame_pad_m: float = default("report_frame_pad_m")


def _placed(vertices: np.ndarray, sweep: Sweep, link: int, config: np.ndarray) -> np.ndarray:
    tf = sweep.link_transforms(np.asarray(config, dtype=np.float64)[None])[0, link]
    return vertices @ tf[:3, :3].T + tf[:3, 3]


def _platform_item(spans: SpanSet) -> dict[str, Any]:
    anchors = np.asarray(spans.robot.platform_anchors, dtype=np.float64)
    vertices: list[np.ndarray] = []
    triangles: list[list[int]] = []
    base = 0
    for poly in platform_outline(anchors):
        poly = np.asarray(poly, dtype=np.float64)
        vertices.append(poly)
        triangles.extend([base, base + j, base + j + 1] for j in range(1, len(poly) - 1))
        base += len(poly)
    mesh = None
    if vertices:
        mesh = (np.concatenate(vertices), np.asarray(triangles, dtype=np.int64).reshape(-1, 3))
    return {
        "kind": "platform",
        "name": "platform",
        "group": "platform",
        "visible": True,
        "points": anchors.tolist(),
        "mesh": mesh,
    }


def placed_links(
    sweep: Sweep, config: dict[str, float]
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(link name, vertices (V, 3) in the platform frame, triangles (T, 3)) of every
    link of ``sweep``'s device at the configuration ``config`` (coordinate name ->
    value, as a witness gives it): the device as `spans_figure` draws it."""
    q = np.array([float(config[n]) for n in sweep.names], dtype=np.float64)
    tfs = sweep.link_transforms(q[None])[0]
    return [
        (link.name, link.vertices @ tfs[k][:3, :3].T + tfs[k][:3, 3], link.triangles)
        for k, link in enumerate(sweep.device.links)
    ]


def coordinate_names_kinds(sweep: Sweep) -> dict[str, str]:
    """Coordinate name -> joint kind (``revolute``, ``prismatic``, ``keyframe``)."""
    return dict(zip(sweep.names, coordinate_kinds(sweep), strict=True))


def _config_of(result: dict[str, Any], names: Sequence[str], exact: bool) -> np.ndarray:
    values = witness_config(result, exact)
    return np.array([float(values[n]) for n in names], dtype=np.float64)


def build_scene(
    spans: SpanSet,
    devices: Sequence[tuple[str, Sweep]],
    report: dict[str, Any],
    swept: Sequence[SweptSet | None] | None = None,
    budget: DisplayBudget | None = None,
) -> dict[str, Any]:
    """The scene of one verification.

    devices : (device name, sweep) in the report's order
    report : the verification JSON (span or exact mode) of these spans and devices
    swept : per device, its `cablespan.geometry.design.swept.SweptSet` (None: not drawn)
    """
    budget = budget or DisplayBudget()
    exact = report.get("mode") == "exact"
    results = report["results"]
    order = by_severity(results)
    rank = {k: n for n, k in enumerate(order)}
    worst = order[0] if order else None
    robot = spans.robot
    cable_index = {name: i for i, name in enumerate(robot.names)}
    multi = len(devices) > 1

    # Display meshes of the links, decimated once.
    display = {
        name: [
            decimated(lk.vertices, lk.triangles, budget.link_triangles) for lk in sw.device.links
        ]
        for name, sw in devices
    }
    items: list[dict[str, Any]] = [_platform_item(spans)]
    links: list[dict[str, Any]] = []
    for d, (dev_name, sweep) in enumerate(devices):
        mine = [k for k in order if results[k]["device"] == dev_name]
        if mine:
            config = _config_of(results[mine[0]], sweep.names, exact)
        else:
            config = 0.5 * (np.asarray(sweep.lower, float) + np.asarray(sweep.upper, float))
        for li, link in enumerate(sweep.device.links):
            label = f"{dev_name}: {link.name}" if multi else link.name
            v, t = display[dev_name][li]
            highlight = (
                worst is not None
                and results[worst]["device"] == dev_name
                and results[worst]["link"] == link.name
            )
            links.append(
                {
                    "kind": "link",
                    "name": label,
                    "group": "links",
                    "device": dev_name,
                    "link": link.name,
                    "visible": True,
                    "highlight": bool(highlight),
                    "config": dict(zip(sweep.names, config.tolist(), strict=True)),
                    "mesh": (_placed(v, sweep, li, config), t),
                }
            )
        if swept is not None and swept[d] is not None:
            for vol in swept[d].volumes:
                if vol is None:
                    continue
                label = f"{dev_name}: {vol.link}" if multi else vol.link
                links.append(
                    {
                        "kind": "swept",
                        "name": f"{label} swept (display only)",
                        "group": "swept",
                        "device": dev_name,
                        "link": vol.link,
                        "visible": False,
                        "poses": vol.poses,
                        "volume_m3": vol.volume,
                        "mesh": decimated(vol.vertices, vol.triangles, budget.link_triangles),
                    }
                )
    drawn = [i["mesh"][0] for i in links if i["kind"] == "link"]
    drawn = drawn or [np.asarray(robot.platform_anchors, dtype=np.float64)]
    lo, hi = framing_box(drawn, budget.frame_margin, budget.frame_pad_m)

    for i, entry in enumerate(spans.polyhedra):
        cut = clipped_polyhedron(entry.normals, entry.points, lo, hi)
        items.append(
            {
                "kind": "span",
                "name": f"cable {robot.names[i]}",
                "group": "cables",
                "cable": robot.names[i],
                "visible": True,
                "clipped": True,
                "highlight": worst is not None
                and not exact
                and results[worst]["cable"] == robot.names[i],
                "mesh": cut,
            }
        )
    items.extend(links)

    by_device = dict(devices)
    for k, r in enumerate(results):
        sweep = by_device[r["device"]]
        li = sweep.device.link_index[r["link"]]
        config = _config_of(r, sweep.names, exact)
        with_mesh = rank[k] < budget.witness_meshes and k != worst
        v, t = display[r["device"]][li]
        item: dict[str, Any] = {
            "kind": "witness",
            "name": f"{r['cable']} × {r['link']} ({r['verdict']})",
            "group": "witnesses",
            "device": r["device"],
            "cable": r["cable"],
            "link": r["link"],
            "verdict": r["verdict"],
            "severity": rank[k],
            "highlight": k == worst,
            "visible": r["verdict"] in SHOWN_VERDICTS,
            "config": dict(zip(sweep.names, config.tolist(), strict=True)),
            "mesh": (_placed(v, sweep, li, config), t) if with_mesh else None,
        }
        if exact:
            w = r["witness"]
            c = cable_index[r["cable"]]
            rot = robot.euler.matrices(np.asarray(w["angles_rad"], dtype=np.float64)[None])[0]
            a_platform = rot.T @ (robot.base_anchors[c] - np.asarray(w["position_m"]))
            item["cable_segment"] = [robot.platform_anchors[c].tolist(), a_platform.tolist()]
            seen = clipped_segment(robot.platform_anchors[c], a_platform, lo, hi)
            item["cable_segment_shown"] = None if seen is None else seen.tolist()
            item["nearest"] = [w["cable_point_platform"], w["link_point_platform"]]
            item["pose"] = {"position_m": w["position_m"], "angles_deg": w["angles_deg"]}
        elif r.get("nearest_span") is not None and r.get("nearest_link") is not None:
            item["nearest"] = [r["nearest_span"], r["nearest_link"]]
        items.append(item)
    notes = [n for s in (swept or []) if s is not None for n in s.notes]
    return {
        "frame": "platform",
        "units": "m",
        "exact": exact,
        "box": {"min": lo.tolist(), "max": hi.tolist()},
        "worst": worst,
        "notes": notes,
        "items": items,
    }


def scene_json(scene: dict[str, Any]) -> dict[str, Any]:
    """The scene without its mesh arrays (each item keeps ``vertices`` and
    ``triangles`` counts and its drawn ``bounds``), for the page's ``scene-data``."""
    out = []
    for item in scene["items"]:
        entry = {k: v for k, v in item.items() if k != "mesh"}
        mesh = item.get("mesh")
        if mesh is not None:
            v, t = mesh
            entry["vertices"] = int(v.shape[0])
            entry["triangles"] = int(t.shape[0])
            entry["bounds"] = [v.min(axis=0).tolist(), v.max(axis=0).tolist()]
        out.append(entry)
    return {**scene, "items": out}
