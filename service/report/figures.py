"""PNG figures drawn with matplotlib's Agg canvas (headless, no display, no pyplot state).

* `spans_figure`: every cable's span polyhedron around the platform and the device,
  in the platform frame, as top, front and side projections (the paper's style).
* `clearance_figure`: the certified clearance of every (cable, link) pair as a bar,
  the most severe on top, a collision as a red bar to minus its penetration depth.

Both use matplotlib's constrained layout, so no label is cut; the tests check that
every text's box lies inside the figure and that no two overlap.

Both read the machine JSON (``cablespan spans --json`` and ``cablespan verify --json``,
the same as the HTTP responses), so a remote client draws the same figures as the
command line. The output bytes are deterministic for given inputs.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

# The worst pair's cable and link, in every figure and in the HTML report's 3D view.
HIGHLIGHT = "#e000e0"
VERDICT_COLOURS = {
    "clear": "#2e7d32",
    "contact": "#ef6c00",
    "collision": "#c62828",
    "undecided": "#6d6d6d",
    "uncertified": "#8d6e63",
}
_DPI = 110


def cable_colour(index: int) -> str:
    """The colour of cable ``index`` in every figure and in the HTML report."""
    palette = (
        "#1f77b4",
        "#ff7f0e",
        "#2ca02c",
        "#d62728",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#17becf",
        "#bcbd22",
        "#7f7f7f",
    )
    return palette[index % len(palette)]


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=_DPI, metadata={"Software": None})
    return out.getvalue()


def platform_outline(platform_anchors: np.ndarray) -> list[np.ndarray]:
    """Faces of the convex hull of the platform anchors (the platform as drawn), each a
    (k, 3) polygon; a flat or degenerate anchor set gives one polygon or none."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(platform_anchors, dtype=np.float64)
    if pts.shape[0] < 3:
        return []
    try:
        hull = ConvexHull(pts)
    except QhullError:
        centre = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centre)
        uv = (pts - centre) @ vt[:2].T
        order = np.argsort(np.arctan2(uv[:, 1], uv[:, 0]))
        return [pts[order]]
    return [pts[s] for s in hull.simplices]


PROJECTIONS = (("x", "y", "top view"), ("x", "z", "front view"), ("y", "z", "side view"))
_AXIS = {"x": 0, "y": 1, "z": 2}


def _hull_2d(points: np.ndarray) -> np.ndarray | None:
    """(k, 2) the convex hull polygon of 2D points (None when flat)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    return points[hull.vertices]


def spans_figure(
    spans: dict[str, Any],
    platform_anchors: Sequence[Sequence[float]],
    links: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
    highlight: tuple[str, str] | None = None,
) -> bytes:
    """The PNG of `spans_plot`."""
    return _png(spans_plot(spans, platform_anchors, links, highlight))


def spans_plot(
    spans: dict[str, Any],
    platform_anchors: Sequence[Sequence[float]],
    links: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
    highlight: tuple[str, str] | None = None,
) -> Figure:
    """Every span polyhedron (``spans["spans"][k]["vertices"]``) with the
    platform and the device, in the platform frame, as three orthogonal projections
    (top, front, side: the style of Lesellier & Gouttefarde's figures).

    links : (name, vertices (V, 3), triangles (T, 3)) of each device link placed in the
        platform frame; when given, the views are framed on the device and platform (the
        spans run out of the frame), else on the whole spans.
    highlight : (cable, link) drawn in `HIGHLIGHT` (the worst pair of a report).
    """
    entries = spans["spans"]
    anchors = np.asarray(platform_anchors, dtype=np.float64).reshape(-1, 3)
    if links:
        pts = np.concatenate([np.asarray(v, dtype=np.float64) for _, v, _ in links] + [anchors])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = 0.25 * float(np.max(hi - lo)) + 0.05
        lo, hi = lo - pad, hi + pad
    else:
        pts = np.concatenate([np.asarray(s["vertices"], dtype=np.float64) for s in entries])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
    # A fixed layout (no layout engine: one draw instead of two); the figure test
    # checks that no text leaves the figure or overlaps another.
    fig = Figure(figsize=(13.0, 5.4))
    axes = fig.subplots(1, 3)
    fig.subplots_adjust(left=0.055, right=0.99, bottom=0.2, top=0.86, wspace=0.3)
    hl_cable, hl_link = highlight if highlight is not None else (None, None)
    for ax, (u, w, title) in zip(axes, PROJECTIONS, strict=True):
        iu, iw = _AXIS[u], _AXIS[w]
        for i, span in enumerate(entries):
            v = np.asarray(span["vertices"], dtype=np.float64)[:, [iu, iw]]
            poly = _hull_2d(v)
            if poly is None:
                continue
            hot = span["cable"] == hl_cable
            colour = HIGHLIGHT if hot else cable_colour(i)
            ax.fill(*poly.T, color=colour, alpha=0.16 if hot else 0.1, linewidth=0)
            ax.plot(*np.vstack([poly, poly[:1]]).T, color=colour, linewidth=1.4 if hot else 0.8)
        platform = _hull_2d(anchors[:, [iu, iw]])
        if platform is not None:
            ax.fill(*platform.T, color="#303030", alpha=0.85, linewidth=0)
        ax.plot(anchors[:, iu], anchors[:, iw], "o", color="#000000", markersize=2.5)
        for name, v, t in links:
            hot = name == hl_link
            tri = np.asarray(v, dtype=np.float64)[np.asarray(t, dtype=np.int64)][:, :, [iu, iw]]
            ax.add_collection(
                PolyCollection(
                    tri,
                    facecolors=HIGHLIGHT if hot else "#455a64",
                    edgecolors="none",
                    alpha=1.0,
                    zorder=3 if hot else 2,
                )
            )
        ax.set_xlim(lo[iu], hi[iu])
        ax.set_ylim(lo[iw], hi[iw])
        ax.set_aspect("equal", adjustable="box")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(5))
        ax.set_xlabel(f"{u} (m)")
        ax.set_ylabel(f"{w} (m)")
        ax.set_title(title, fontsize=10)
        ax.grid(color="#e0e0e0", linewidth=0.5)
    handles = [
        Patch(
            facecolor=HIGHLIGHT if s["cable"] == hl_cable else cable_colour(i),
            alpha=0.6,
            label=f"cable {s['cable']}",
        )
        for i, s in enumerate(entries)
    ]
    if links:
        handles.append(Patch(facecolor="#455a64", label="device"))
        if hl_link is not None:
            handles.append(Patch(facecolor=HIGHLIGHT, label=f"worst pair: link {hl_link}"))
    fig.legend(
        handles=handles,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=min(len(handles), 6),
        fontsize=8,
        frameon=False,
    )
    method = spans.get("method", "")
    what = "and the device " if links else ""
    fig.suptitle(
        f"{spans.get('robot', 'robot')}: the {len(entries)} cable spans ({method}) {what}"
        "around the platform, platform frame",
        fontsize=11,
    )
    return fig


def clearance_rows(report: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per (device, cable, link) of a verification report: label, lower, upper,
    margin, penetration depth (metres; 0 unless a collision) and verdict, the most
    severe first (`cablespan.service.report.headline.by_severity`)."""
    from cablespan.service.report.headline import by_severity

    results = report["results"]
    devices = {r["device"] for r in results}
    rows = []
    for k in by_severity(results):
        r = results[k]
        label = f"{r['cable']} × {r['link']}"
        if len(devices) > 1:
            label = f"{r['device']}: {label}"
        pen = r.get("penetration") or {}
        rows.append(
            {
                "label": label,
                "lower_m": float(r["lower_m"]),
                "upper_m": float(r["upper_m"]),
                "margin_m": float(r["margin_m"]),
                "depth_m": float(pen.get("depth_m", 0.0)) if r["verdict"] == "collision" else 0.0,
                "verdict": r["verdict"],
            }
        )
    return rows


def clearance_figure(report: dict[str, Any]) -> bytes:
    """The PNG of `clearance_plot`."""
    return _png(clearance_plot(report))


def clearance_plot(report: dict[str, Any]) -> Figure:
    """Bar chart, the most severe pair on top: each pair's certified clearance
    (its lower bound, mm) as a bar coloured by verdict, a collision as a red bar to
    minus its penetration depth with the depth written beside it, the interval
    [lower, upper] as a thin black whisker and the margin as a dashed line."""
    rows = clearance_rows(report)
    n = len(rows)
    # Margins from the measured label widths (one measurement per label, no layout
    # engine: a report of a 7-joint arm has about a hundred rows).
    width_in, height_in = 9.0, max(3.4, 0.24 * n + 1.9)
    fig = Figure(figsize=(width_in, height_in))
    measure = RendererAgg(10, 10, _DPI)
    font = FontProperties(size=7)
    label_px = max(
        (measure.get_text_width_height_descent(r["label"], font, ismath=False)[0] for r in rows),
        default=0.0,
    )
    left = (label_px / _DPI + 0.2) / width_in
    bottom, top = 1.05 / height_in, 1.0 - 0.42 / height_in
    fig.subplots_adjust(left=left, right=1.0 - 0.3 / width_in, bottom=bottom, top=top)
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(n)[::-1]
    lower = np.array([r["lower_m"] for r in rows]) * 1e3
    upper = np.array([r["upper_m"] for r in rows]) * 1e3
    margin = np.array([r["margin_m"] for r in rows]) * 1e3
    depth = np.array([r["depth_m"] for r in rows]) * 1e3
    collision = np.array([r["verdict"] == "collision" for r in rows], dtype=bool)
    value = np.where(collision, -depth, lower)
    colours = [VERDICT_COLOURS.get(r["verdict"], "#444444") for r in rows]
    ax.barh(y, value, height=0.62, color=colours, edgecolor="#202020", linewidth=0.4)
    spread = ~collision & (upper > lower)
    ax.hlines(y[spread], lower[spread], upper[spread], color="#202020", linewidth=0.9)
    # Linear up to a few margins, logarithmic beyond: small clearances, the margin and
    # a penetration stay readable next to metre-sized clearances.
    top = float(max(upper.max(initial=0.0), margin.max(initial=0.0), 1.0))
    linthresh = max(10.0, 5.0 * float(margin.max(initial=0.0)), float(depth.max(initial=0.0)))
    ax.set_xscale("symlog", linthresh=linthresh, linscale=1.0)
    left = -1.6 * float(depth.max(initial=0.0)) if collision.any() else 0.0
    ax.set_xlim(left=left, right=top * 1.5)
    for m in np.unique(margin):
        ax.axvline(m, color="#000000", linestyle="--", linewidth=1.0)
    ax.axvline(0.0, color="#000000", linewidth=0.8)
    for yy, d in zip(y[collision], depth[collision], strict=True):
        ax.text(
            linthresh * 0.05,
            yy,
            f"penetration {d:.1f} mm",
            va="center",
            ha="left",
            fontsize=8,
            color=VERDICT_COLOURS["collision"],
            fontweight="bold",
        )
    ax.set_yticks(y)
    ax.set_yticklabels([r["label"] for r in rows], fontsize=7)
    ax.set_ylim(-0.7, n - 0.3)
    ax.set_xlabel(f"certified clearance (mm; linear below {linthresh:.3g}, log above)")
    mode = report.get("mode", "span")
    ax.set_title(f"clearance per cable and link ({mode} mode), most severe first", fontsize=10)
    ax.grid(axis="x", color="#dddddd", linewidth=0.6)
    ax.set_axisbelow(True)
    used = [v for v in VERDICT_COLOURS if any(r["verdict"] == v for r in rows)]
    handles = [Patch(facecolor=VERDICT_COLOURS[v], label=v) for v in used]
    handles.append(Line2D([], [], color="#000000", linestyle="--", label="margin"))
    handles.append(Line2D([], [], color="#202020", linewidth=0.9, label="[lower, upper]"))
    fig.legend(
        handles=handles,
        fontsize=8,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.04 / height_in),
        ncol=len(handles),
        frameon=False,
    )
    return fig
