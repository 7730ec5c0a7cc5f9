"""PNG figures drawn with matplotlib's Agg canvas (headless, no display, no pyplot state).

* `spans_figure`: every cable's span polyhedron around the platform, in the platform
  frame, seen from two angles (the style of Lesellier & Gouttefarde's Fig. 10).
* `clearance_figure`: the certified clearance interval [lower, upper] of every
  (cable, link) pair as a bar against its margin.

Both read the machine JSON (``cablespan spans --json`` and ``cablespan verify --json``,
the same as the HTTP responses), so a remote client draws the same figures as the
command line. The output bytes are deterministic for given inputs.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

# Two viewpoints (elevation, azimuth in degrees): from above one corner, and from
# slightly below the opposite corner, where the free space below the platform shows.
VIEWS = ((24.0, -58.0), (-8.0, 125.0))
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


def spans_figure(spans: dict[str, Any], platform_anchors: Sequence[Sequence[float]]) -> bytes:
    """PNG of every span polyhedron (``spans["spans"][k]["vertices"]`` and ``faces``)
    with the platform, in the platform frame, from the two `VIEWS`."""
    fig = Figure(figsize=(12.0, 5.6))
    entries = spans["spans"]
    platform = platform_outline(np.asarray(platform_anchors, dtype=np.float64))
    all_pts = np.concatenate([np.asarray(s["vertices"], dtype=np.float64) for s in entries])
    lo, hi = all_pts.min(axis=0), all_pts.max(axis=0)
    for k, (elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        for i, span in enumerate(entries):
            v = np.asarray(span["vertices"], dtype=np.float64)
            polys = [v[f["vertices"]] for f in span["faces"]]
            colour = cable_colour(i)
            ax.add_collection3d(
                Poly3DCollection(
                    polys, facecolors=colour, edgecolors=colour, linewidths=0.4, alpha=0.16
                )
            )
            apex = np.asarray(span["apex"], dtype=np.float64)
            ax.scatter(*apex, color=colour, s=8, depthshade=False)
        if platform:
            ax.add_collection3d(
                Poly3DCollection(
                    platform, facecolors="#303030", edgecolors="#000000", linewidths=0.3, alpha=0.9
                )
            )
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(f"elevation {elev:g}°, azimuth {azim:g}°", fontsize=9)
    handles = [
        Patch(facecolor=cable_colour(i), alpha=0.6, label=f"cable {s['cable']}")
        for i, s in enumerate(entries)
    ]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(entries), 8), fontsize=8)
    method = spans.get("method", "")
    fig.suptitle(
        f"{spans.get('robot', 'robot')}: the {len(entries)} cable spans ({method}) around "
        "the platform, platform frame",
        fontsize=11,
    )
    fig.subplots_adjust(left=0.02, right=0.98, top=0.9, bottom=0.12, wspace=0.05)
    return _png(fig)


def clearance_rows(report: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per (device, cable, link) of a verification report: label, lower, upper,
    margin (metres) and verdict, in report order."""
    rows = []
    devices = {r["device"] for r in report["results"]}
    for r in report["results"]:
        label = f"{r['cable']} × {r['link']}"
        if len(devices) > 1:
            label = f"{r['device']}: {label}"
        rows.append(
            {
                "label": label,
                "lower_m": float(r["lower_m"]),
                "upper_m": float(r["upper_m"]),
                "margin_m": float(r["margin_m"]),
                "verdict": r["verdict"],
            }
        )
    return rows


def clearance_figure(report: dict[str, Any]) -> bytes:
    """PNG bar chart: for each pair, a bar from the certified lower bound to the upper
    bound (mm), coloured by verdict, a diamond at the upper bound (attained at the
    witness) and the pair's margin as a black tick."""
    rows = clearance_rows(report)
    n = len(rows)
    fig = Figure(figsize=(9.0, max(3.0, 0.26 * n + 1.6)))
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(n)[::-1]
    lower = np.array([r["lower_m"] for r in rows]) * 1e3
    upper = np.array([r["upper_m"] for r in rows]) * 1e3
    margin = np.array([r["margin_m"] for r in rows]) * 1e3
    width = np.maximum(upper - lower, 0.0)
    colours = [VERDICT_COLOURS.get(r["verdict"], "#444444") for r in rows]
    ax.barh(y, width, left=lower, height=0.6, color=colours, edgecolor="#202020", linewidth=0.4)
    # A closed interval (a collision at 0) is a bar of no width: mark it.
    ax.scatter(upper, y, marker="D", s=22, color=colours, edgecolors="#202020", zorder=3)
    ax.scatter(margin, y, marker="|", s=200, color="#000000", linewidths=2.0, zorder=4)
    # Linear up to a few margins, logarithmic beyond: small clearances and the margin
    # stay readable next to metre-sized ones.
    linthresh = max(10.0, 5.0 * float(margin.max(initial=0.0)))
    ax.set_xscale("symlog", linthresh=linthresh, linscale=1.0)
    ax.set_xlim(left=0.0, right=max(float(upper.max(initial=0.0)), linthresh) * 1.3)
    ax.set_yticks(y)
    ax.set_yticklabels([r["label"] for r in rows], fontsize=7)
    ax.set_xlabel(
        f"certified clearance [lower, upper] (mm; linear below {linthresh:g} mm, log above); "
        "diamond: upper, black tick: margin"
    )
    mode = report.get("mode", "span")
    ax.set_title(f"clearance per cable and link ({mode} mode)", fontsize=10)
    ax.grid(axis="x", color="#dddddd", linewidth=0.6)
    ax.set_axisbelow(True)
    used = [v for v in VERDICT_COLOURS if any(r["verdict"] == v for r in rows)]
    handles = [Patch(facecolor=VERDICT_COLOURS[v], label=v) for v in used]
    ax.legend(handles=handles, fontsize=8, loc="lower right")
    fig.subplots_adjust(left=0.22, right=0.97, top=0.93, bottom=max(0.06, 0.9 / (n + 4)))
    return _png(fig)
