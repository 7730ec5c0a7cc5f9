"""A study's HTML report: one self-contained page (plotly.js embedded, no network).

It shows what the study found (`cablespan.service.studies.tables.summary`), a
parallel-coordinates view and a scatter matrix of the parameters and the certified
minimum clearance, each point coloured by its outcome (every pair clear, some pair
not clear, the point failed), and, when the document names two objectives, the
Pareto front of the feasible points (docs/studies.md §6). The table of points links
each row to its verification (``GET /v1/studies/{id}/points/{index}`` on the service).
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from cablespan.service.studies.tables import summary

if TYPE_CHECKING:
    from cablespan.service.studies.document import Study

# Outcome of a point -> (code in the colour scale, colour, label).
OUTCOMES = {
    "clear": (0, "#2ca02c", "every pair clear"),
    "not_clear": (1, "#d62728", "some pair not clear"),
    "failed": (2, "#7f7f7f", "failed"),
}


def outcome(row: dict[str, Any]) -> str:
    """``clear``, ``not_clear`` or ``failed``."""
    if row["status"] != "ok":
        return "failed"
    return "clear" if row["feasible"] else "not_clear"


def pareto_front(
    rows: Sequence[dict[str, Any]], objectives: Sequence[tuple[str, str]]
) -> list[dict[str, Any]]:
    """The feasible rows not dominated on ``objectives`` (``(column, "max" | "min")``):
    no other feasible row is at least as good on both and better on one. Sorted by
    the first objective."""
    sign = [1.0 if goal == "max" else -1.0 for _, goal in objectives]
    pts = [
        (r, [s * float(r[c]) for (c, _), s in zip(objectives, sign, strict=True)])
        for r in rows
        if r["status"] == "ok" and r["feasible"]
    ]
    front = [
        r
        for r, v in pts
        if not any(
            all(w_k >= v_k for w_k, v_k in zip(w, v, strict=True)) and w != v for _, w in pts
        )
    ]
    return sorted(front, key=lambda r: float(r[objectives[0][0]]))


def study_html(study: Study, rows: Sequence[dict[str, Any]], point_url: str | None = None) -> str:
    """The report page. ``point_url``: a format string with ``{index}`` linking each
    point to its verification (the service's), or None (no links)."""
    import plotly.graph_objects as go

    ordered = sorted(rows, key=lambda r: int(r["index"]))
    found = summary(ordered, study.parameters)
    codes = [OUTCOMES[outcome(r)][0] for r in ordered]
    scale = [
        [0.0, OUTCOMES["clear"][1]],
        [0.5, OUTCOMES["not_clear"][1]],
        [1.0, OUTCOMES["failed"][1]],
    ]
    columns = [p.path for p in study.parameters] + ["min_clearance_lower_m"]

    def values(column: str) -> list[float]:
        return [float(r[column]) if r.get(column) is not None else float("nan") for r in ordered]

    parcoords = go.Figure(
        go.Parcoords(
            line={"color": codes, "colorscale": scale, "cmin": 0, "cmax": 2},
            dimensions=[{"label": c, "values": values(c)} for c in columns],
        )
    )
    parcoords.update_layout(title="Parallel coordinates (green: every pair clear)")
    splom = go.Figure(
        go.Splom(
            dimensions=[{"label": c, "values": values(c)} for c in columns],
            marker={"color": codes, "colorscale": scale, "cmin": 0, "cmax": 2, "size": 5},
            text=[f"point {r['index']}: {outcome(r)}" for r in ordered],
            diagonal_visible=False,
        )
    )
    splom.update_layout(title="Scatter matrix", height=220 * len(columns) + 100)
    figures = [parcoords, splom]
    objectives = study.objectives
    if len(objectives) == 2:
        front = pareto_front(ordered, objectives)
        (cx, gx), (cy, gy) = objectives
        pareto = go.Figure()
        pareto.add_scatter(
            x=values(cx),
            y=values(cy),
            mode="markers",
            marker={"color": codes, "colorscale": scale, "cmin": 0, "cmax": 2},
            name="points",
        )
        pareto.add_scatter(
            x=[r[cx] for r in front],
            y=[r[cy] for r in front],
            mode="lines+markers",
            name="Pareto front",
        )
        pareto.update_layout(
            title=f"Pareto front ({gx} {cx}, {gy} {cy})", xaxis_title=cx, yaxis_title=cy
        )
        figures.append(pareto)
    parts = [
        fig.to_html(full_html=False, include_plotlyjs=(k == 0)) for k, fig in enumerate(figures)
    ]
    return _page(study, found, ordered, parts, point_url)


def _page(
    study: Study,
    found: dict[str, Any],
    rows: Sequence[dict[str, Any]],
    figures: Sequence[str],
    point_url: str | None,
) -> str:
    esc = html.escape
    best = found["best"]
    best_text = (
        "no point has every pair clear"
        if best is None
        else f"best: point {best['index']}, certified minimum clearance "
        f"[{best['min_clearance_lower_m']:.6g}, {best['min_clearance_upper_m']:.6g}] m at "
        + ", ".join(f"{esc(k)} = {v:g}" for k, v in best["values"].items())
    )
    head = [esc(p.path) for p in study.parameters] + ["outcome", "min clearance lower (m)"]
    lines = []
    for r in rows:
        index = str(r["index"])
        if point_url is not None:
            index = f'<a href="{esc(point_url.format(index=r["index"]))}">{index}</a>'
        cells = [f"{r[p.path]:g}" for p in study.parameters] + [
            outcome(r),
            "" if r["min_clearance_lower_m"] is None else f"{r['min_clearance_lower_m']:.6g}",
        ]
        lines.append(
            f"<tr><td>{index}</td>" + "".join(f"<td>{esc(c)}</td>" for c in cells) + "</tr>"
        )
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{esc(study.name)}: design study</title>
<style>body{{font-family:sans-serif;margin:2em}} td,th{{padding:2px 8px;text-align:right}}</style>
</head><body>
<h1>{esc(study.name)}</h1>
<p id="summary">{found["points"]} points ({esc(study.sampler)}), {found["failed"]} failed,
{found["feasible"]} with every pair clear; {best_text}.</p>
{"".join(figures)}
<h2>Points</h2>
<table id="points"><tr><th>point</th>{"".join(f"<th>{h}</th>" for h in head)}</tr>
{"".join(lines)}
</table></body></html>
"""
