"""The readable results of ``cablespan verify``: rich tables of span mode's and exact
mode's pairs and of the admissible joint ranges, with their title and summary lines.

Each function takes the report JSON (the same dict ``--json`` prints) and returns the
blocks to print in order: plain lines and rich `Table`s (`cablespan.service.cli.console`
prints them, as plain text when stdout is not a terminal). Lengths are in millimetres;
Euler angles and revolute joints in degrees.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from cablespan.service.cli.console import table, verdict_text
from rich.table import Table

if TYPE_CHECKING:
    from cablespan.geometry.model.robot import Robot
    from cablespan.geometry.model.sweep import Sweep
    from cablespan.geometry.options import VerifyOptions
    from cablespan.service.documents import DeviceSweep

Block = str | Table


def clearance_line(summary: dict[str, Any]) -> str:
    """The true minimum clearance over all pairs, its pair, and open intervals."""
    c = summary["clearance"]
    line = (
        f"true minimum clearance in [{c['lower_m'] * 1e3:.3f}, {c['upper_m'] * 1e3:.3f}] mm: "
        f"cable {c['cable']} × {c['link']}"
    )
    n = summary["intervals_not_closed"]
    line += f"; {n} interval{'s' if n > 1 else ''} not closed to the tolerance" if n else ""
    undecided = summary["verdicts"].get("undecided", 0)
    if undecided:
        width = summary["widest_undecided_m"] * 1e3
        line += f"; {undecided} undecided, the widest interval {width:.3f} mm wide"
    return line


def exact_table(
    report: dict[str, Any], robot: Robot, entry: DeviceSweep, options: VerifyOptions
) -> list[Block]:
    """`cablespan verify --mode exact`: the exact verdict and the certified interval of
    the true cable–link distance per (cable, link), with the witness pose (position mm,
    Euler angles and revolute joints in degrees)."""
    kinds = coordinate_kinds(entry.sweep)
    columns = ["cable", "link", "span", "exact", "lower mm", "upper mm", "margin mm", "nodes"]
    tab = table([*columns, "witness pose"], right=(4, 5, 6, 7))
    for r in report["results"]:
        w = r["witness"]
        pose = (
            "p=("
            + ", ".join(fixed(v * 1e3, 0) for v in w["position_m"])
            + ") mm θ=("
            + ", ".join(fixed(v, 2) for v in w["angles_deg"])
            + ")° "
            + " ".join(witness_text(n, v, kinds[n]) for n, v in w["config"].items())
        )
        tab.add_row(
            r["cable"],
            r["link"],
            r["span_verdict"],
            verdict_text(r["verdict"]),
            f"{r['lower_m'] * 1e3:.3f}",
            f"{r['upper_m'] * 1e3:.3f}",
            f"{r['margin_m'] * 1e3:.3f}",
            str(r["nodes"]),
            pose.rstrip(),
        )
    summary, timing = report["summary"], report["timing"]
    counts = summary["verdicts"]
    title = (
        f"robot {robot.name}, {robot.n_cables} cables; device {entry.device.name}, "
        f"{len(entry.device.links)} links; exact mode"
        f"{' (clearance)' if report['clearance'] else ''}; tolerance "
        f"{options.tolerance_m * 1e3:g} mm, safety margin {options.safety_margin_m * 1e3:g} mm"
    )
    footer = (
        f"verdicts: {counts['collision']} collision, {counts['clear']} clear, "
        f"{counts['undecided']} undecided; minimum clearance "
        f"{summary['min_clearance_m'] * 1e3:.3f} mm; spans {timing['spans_s'] * 1e3:.0f} ms, "
        f"verify {timing['verify_s'] * 1e3:.0f} ms; {report['nodes']} nodes"
    )
    return [title, tab, footer]


def verify_table(
    report: dict[str, Any], robot: Robot, entry: DeviceSweep, options: VerifyOptions
) -> list[Block]:
    """`cablespan verify` (span mode): one row per (cable, link), then a summary line."""
    kinds = coordinate_kinds(entry.sweep)
    columns = ["cable", "link", "verdict", "lower mm", "upper mm", "margin mm", "witness"]
    tab = table([*columns, "nodes"], right=(3, 4, 5, 7))
    for r in report["results"]:
        tab.add_row(
            r["cable"],
            r["link"],
            verdict_text(r["verdict"]),
            f"{r['lower_m'] * 1e3:.3f}",
            f"{r['upper_m'] * 1e3:.3f}",
            f"{r['margin_m'] * 1e3:.3f}",
            " ".join(
                witness_text(name, value, kinds[name]) for name, value in r["witness"].items()
            ),
            str(r["nodes"]),
        )
    summary, timing = report["summary"], report["timing"]
    worst, counts = summary["worst"], summary["verdicts"]
    title = (
        f"robot {robot.name}, {robot.n_cables} cables; device {entry.device.name}, "
        f"{len(entry.device.links)} links; tolerance {options.tolerance_m * 1e3:g} mm, "
        f"safety margin {options.safety_margin_m * 1e3:g} mm"
    )
    footer = (
        f"verdicts: {counts['clear']} clear, {counts['contact']} contact, "
        f"{counts['undecided']} undecided; worst: cable {worst['cable']} × {worst['link']} "
        f"[{worst['lower_m'] * 1e3:.3f}, {worst['upper_m'] * 1e3:.3f}] mm; "
        f"minimum clearance {summary['min_clearance_m'] * 1e3:.3f} mm; "
        f"spans {timing['spans_s'] * 1e3:.0f} ms, verify {timing['verify_s'] * 1e3:.0f} ms; "
        f"{report['queries']} distance queries"
    )
    return [title, tab, footer]


def admissible_table(items: list[dict[str, Any]]) -> list[Block]:
    """One row per joint range: link, joint, status, from, to (degrees or mm), the
    cables a collision range hits."""
    tab = table(["link", "joint", "status", "from", "to", "cables"], right=(3, 4))
    for item in items:
        deg = item["kind"] == "revolute"
        for r in item["ranges"]:
            lo, hi = (
                (r["lower_deg"], r["upper_deg"])
                if deg
                else (r["lower_m"] * 1e3, r["upper_m"] * 1e3)
            )
            unit = "°" if deg else " mm"
            tab.add_row(
                item["link"],
                item["joint"],
                verdict_text(r["status"]),
                f"{fixed(lo, 2)}{unit}",
                f"{fixed(hi, 2)}{unit}",
                ", ".join(r["cables"]),
            )
    return ["admissible joint ranges (clear: certified for every pose and other joints):", tab]


def paving_table(items: list[dict[str, Any]]) -> list[Block]:
    """One line per paved pair: the volume fractions, boxes, and the collision boxes'
    span (the smallest box holding them: where in the workspace it hits)."""
    lines: list[Block] = [
        "workspace paving (clear: certified for every pose of the box and configuration):"
    ]
    for item in items:
        f, boxes = item["fractions"], item["boxes"]
        line = (
            f"cable {item['cable']} × {item['link']}: {100 * f['clear']:.1f}% clear, "
            f"{100 * f['collision']:.1f}% collision, {100 * f['undecided']:.1f}% undecided "
            f"of the workspace; {len(boxes)} boxes"
        )
        hits = [b for b in boxes if b["status"] == "collision"]
        if hits:
            lo = [min(b["position_min_m"][k] for b in hits) * 1e3 for k in range(3)]
            hi = [max(b["position_max_m"][k] for b in hits) * 1e3 for k in range(3)]
            where = " ".join(f"[{a:.0f}, {b:.0f}]" for a, b in zip(lo, hi, strict=True))
            line += f"; collisions for p in {where} mm"
        lines.append(line + ("" if item["complete"] else " (budget cut it short)"))
    return lines


def coordinate_kinds(sweep: Sweep) -> dict[str, str]:
    """Configuration name -> 'revolute' | 'prismatic' | 'keyframe'."""
    from cablespan.geometry.model.sweep import JointSweep

    if isinstance(sweep, JointSweep):
        return {
            sweep.device.joints[j].name: sweep.device.joints[j].kind for j in sweep.device.moving
        }
    return {name: "keyframe" for name in sweep.names}


def fixed(value: float, digits: int) -> str:
    """Fixed-point text without a minus sign on values that round to zero."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def witness_text(name: str, value: float, kind: str) -> str:
    if kind == "revolute":
        return f"{name}={fixed(math.degrees(value), 2)}°"
    if kind == "prismatic":
        return f"{name}={fixed(value * 1e3, 3)}mm"
    return f"{name}={fixed(value, 4)}"
