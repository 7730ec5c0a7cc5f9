"""The plotly figure of a report's 3D scene (`cablespan.service.report.scene`).

Legend groups (plotly ``legendgroup``), one click toggles a whole group: ``cables``
(one entry per cable's clipped span, in the cable's colour), ``links`` (the device at
the worst pair's witness), ``worst`` (that pair's link and cable in `HIGHLIGHT_COLOUR`,
labelled in the view), ``witnesses`` (the other pairs' witness links, cables and
nearest points), ``swept`` (hidden at first) and ``platform``. The axes are fixed to
the scene's ``box`` (equal sides: true proportions). Coordinates are rounded to a
micrometre: the figure is a picture, never an input.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from cablespan.service.report.figures import HIGHLIGHT, VERDICT_COLOURS, cable_colour

LINK_COLOUR = "#455a64"
SWEPT_COLOUR = "#90a4ae"
PLATFORM_COLOUR = "#263238"
# The worst pair's cable and link: a colour no cable, verdict or link uses.
HIGHLIGHT_COLOUR = HIGHLIGHT
_DECIMALS = 6

GROUP_TITLES = {
    "worst": "worst pair",
    "cables": "cable spans (clipped to the view)",
    "links": "device",
    "witnesses": "other witnesses",
    "swept": "swept volumes",
    "platform": "platform",
}


def _coords(points: Any) -> dict[str, list[float]]:
    p = np.round(np.asarray(points, dtype=np.float64).reshape(-1, 3), _DECIMALS)
    return {"x": p[:, 0].tolist(), "y": p[:, 1].tolist(), "z": p[:, 2].tolist()}


class _Legend:
    """Shows each group's title once and each named entry once."""

    def __init__(self) -> None:
        self.seen: set[tuple[str, str]] = set()
        self.titled: set[str] = set()

    def __call__(self, trace: dict, group: str, entry: str) -> dict:
        trace["legendgroup"] = group
        trace["showlegend"] = (group, entry) not in self.seen
        self.seen.add((group, entry))
        if group not in self.titled:
            trace["legendgrouptitle"] = {"text": GROUP_TITLES.get(group, group)}
            self.titled.add(group)
        trace["name"] = entry
        return trace


def _mesh(item: dict, colour: str, opacity: float, index: int, visible: Any = True) -> dict:
    v, t = item["mesh"]
    t = np.asarray(t, dtype=np.int64).reshape(-1, 3)
    return {
        "type": "mesh3d",
        **_coords(v),
        "i": t[:, 0].tolist(),
        "j": t[:, 1].tolist(),
        "k": t[:, 2].tolist(),
        "color": colour,
        "opacity": opacity,
        "flatshading": True,
        "visible": visible,
        "hovertext": item["name"],
        "hoverinfo": "text",
        "meta": {"item": index, "kind": item["kind"], "part": "mesh"},
    }


def _line(points: Any, colour: str, width: float, index: int, kind: str, part: str) -> dict:
    return {
        "type": "scatter3d",
        "mode": "lines",
        **_coords(points),
        "line": {"color": colour, "width": width},
        "hoverinfo": "skip",
        "meta": {"item": index, "kind": kind, "part": part},
    }


def _label(point: Any, text: str, index: int, kind: str) -> dict:
    return {
        "type": "scatter3d",
        "mode": "markers+text",
        **_coords([point]),
        "text": [text],
        "textposition": "top center",
        "textfont": {"color": HIGHLIGHT_COLOUR, "size": 15},
        "marker": {"size": 4, "color": HIGHLIGHT_COLOUR},
        "hoverinfo": "text",
        "meta": {"item": index, "kind": kind, "part": "label"},
    }


def scene_traces(scene: dict[str, Any], cable_order: Sequence[str]) -> list[dict]:
    """Plotly traces of the scene's items; every trace's ``meta.item`` is its item's
    index, ``meta.part`` what it draws (mesh, cable, nearest, points, label)."""
    colour_of = {name: cable_colour(i) for i, name in enumerate(cable_order)}
    legend = _Legend()
    traces: list[dict] = []
    items = scene["items"]
    worst = next((i for i in items if i["kind"] == "witness" and i.get("highlight")), None)
    pair = f"cable {worst['cable']} × {worst['link']}" if worst is not None else ""
    for k, item in enumerate(items):
        kind, mesh = item["kind"], item.get("mesh")
        if kind == "platform":
            if mesh is not None:
                traces.append(legend(_mesh(item, PLATFORM_COLOUR, 0.9, k), "platform", "platform"))
            anchors = _line(item["points"], "#000000", 1, k, kind, "points")
            anchors.update(mode="markers", marker={"size": 3, "color": "#000000"})
            traces.append(legend(anchors, "platform", "platform"))
        elif kind == "span" and mesh is not None:
            if item.get("highlight"):
                trace = _mesh(item, HIGHLIGHT_COLOUR, 0.22, k)
                traces.append(legend(trace, "worst", f"{pair} (span)"))
            else:
                trace = _mesh(item, colour_of[item["cable"]], 0.1, k)
                traces.append(legend(trace, "cables", item["name"]))
        elif kind == "link":
            if item.get("highlight"):
                traces.append(legend(_mesh(item, HIGHLIGHT_COLOUR, 1.0, k), "worst", pair))
                v = np.asarray(mesh[0])
                low = [*(0.5 * (v.min(axis=0) + v.max(axis=0)))[:2], v.min(axis=0)[2]]
                label = _label(low, f"link {item['link']}", k, kind)
                label["textposition"] = "bottom center"
                traces.append(legend(label, "worst", pair))
            else:
                traces.append(legend(_mesh(item, LINK_COLOUR, 1.0, k), "links", "links"))
        elif kind == "swept":
            trace = _mesh(item, SWEPT_COLOUR, 0.25, k, visible="legendonly")
            traces.append(legend(trace, "swept", "swept volumes (display only)"))
        elif kind == "witness":
            traces.extend(_witness_traces(item, k, colour_of, legend, pair))
    return traces


def _witness_traces(item: dict, k: int, colour_of: dict, legend: _Legend, pair: str) -> list:
    out = []
    visible: Any = True if item["visible"] or item.get("highlight") else "legendonly"
    group, entry = ("worst", pair) if item.get("highlight") else ("witnesses", "witnesses")
    if item.get("mesh") is not None:
        colour = VERDICT_COLOURS.get(item["verdict"], "#2e7d32")
        out.append(legend(_mesh(item, colour, 0.8, k, visible), group, entry))
    shown = item.get("cable_segment_shown")
    if shown is not None:
        if item.get("highlight"):
            line = _line(shown, HIGHLIGHT_COLOUR, 10, k, "witness", "cable")
            out.append(legend(line, group, entry))
            # Labelled at the end of its visible part away from the link (the labels
            # stay apart).
            ends = np.asarray(shown, dtype=np.float64)
            near = np.asarray(item.get("nearest") or [ends[0]], dtype=np.float64)[0]
            far = ends[int(np.argmax(np.linalg.norm(ends - near, axis=1)))]
            out.append(legend(_label(far, f"cable {item['cable']}", k, "witness"), group, entry))
        else:
            line = _line(shown, colour_of[item["cable"]], 5, k, "witness", "cable")
            line["visible"] = visible
            out.append(legend(line, group, entry))
    if item.get("nearest") is not None:
        near = _line(item["nearest"], "#000000", 3, k, "witness", "nearest")
        near.update(mode="lines+markers", marker={"size": 4, "color": ["#d50000", "#000000"]})
        near["line"]["dash"] = "dot"
        near["visible"] = visible
        out.append(legend(near, group, entry))
    return out


def figure(scene: dict[str, Any], cable_order: Sequence[str]) -> dict[str, Any]:
    """The plotly figure (``data``, ``layout``) of ``scene``, axes on its ``box``."""
    lo, hi = scene["box"]["min"], scene["box"]["max"]
    axis = {"showbackground": True, "backgroundcolor": "#f4f6f8", "gridcolor": "#d0d4d8"}
    axes = {
        f"{a}axis": {
            **axis,
            "title": {"text": f"{a} (m)"},
            "range": [round(lo[n], _DECIMALS), round(hi[n], _DECIMALS)],
            "autorange": False,
        }
        for n, a in enumerate("xyz")
    }
    return {
        "data": scene_traces(scene, cable_order),
        "layout": {
            "height": 720,
            "margin": {"l": 0, "r": 0, "t": 10, "b": 0},
            "legend": {
                "groupclick": "togglegroup",
                "itemsizing": "constant",
                "font": {"size": 11},
            },
            "scene": {
                "aspectmode": "cube",
                **axes,
                "camera": {"eye": {"x": 1.45, "y": -1.55, "z": 0.85}},
            },
            "uirevision": "keep",
        },
    }
