"""What a designer reads first: the pairs of a verification sorted by severity, and
the headline sentence naming the worst one.

Severity (docs/designer.md §8): collisions first, deepest penetration first; then
span-mode contacts (smallest upper bound first); then undecided and uncertified
pairs (smallest lower bound first); then clear pairs by ascending certified lower
bound. Ties keep the report's order (a stable sort), so the order is deterministic.

Numbers are shown as a designer types them: millimetres for lengths, degrees for
angles and revolute joints, millimetres for prismatic joints, the bare parameter
for a keyframe sweep's ``s``; never ``-0``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

# Verdict ranks: lower is more severe.
SEVERITY = {"collision": 0, "contact": 1, "undecided": 2, "uncertified": 3, "clear": 4}


def number(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals, ``0`` for anything that rounds to zero
    (no ``-0``)."""
    text = f"{value:.{digits}f}"
    if float(text) == 0.0:
        text = f"{0.0:.{digits}f}"
    return text


def severity_key(result: Mapping[str, Any]) -> tuple[int, float]:
    """Sort key of one result of a verification report (`SEVERITY`, then depth or
    bound)."""
    verdict = result["verdict"]
    rank = SEVERITY.get(verdict, 2)
    if verdict == "collision":
        pen = result.get("penetration") or {}
        return rank, -float(pen.get("depth_m", 0.0))
    if verdict == "contact":
        return rank, float(result["upper_m"])
    return rank, float(result["lower_m"])


def by_severity(results: Sequence[Mapping[str, Any]]) -> list[int]:
    """Indices of ``results`` from the most to the least severe pair."""
    return sorted(range(len(results)), key=lambda k: severity_key(results[k]))


def config_text(config: Mapping[str, float], kinds: Mapping[str, str]) -> str:
    """``name = value unit`` for each coordinate: degrees (revolute), millimetres
    (prismatic), the bare value otherwise (a keyframe parameter)."""
    parts = []
    for name, value in config.items():
        kind = kinds.get(name, "")
        if kind == "revolute":
            parts.append(f"{name} = {number(math.degrees(float(value)), 1)}°")
        elif kind == "prismatic":
            parts.append(f"{name} = {number(float(value) * 1e3, 1)} mm")
        else:
            parts.append(f"{name} = {number(float(value), 3)}")
    return ", ".join(parts)


def pose_text(witness: Mapping[str, Any], euler: str) -> str:
    """The platform pose of an exact-mode witness: position in mm, angles in degrees
    with the Euler convention named."""
    x, y, z = (number(v * 1e3, 1) for v in witness["position_m"])
    angles = ", ".join(number(v, 2) for v in witness["angles_deg"])
    kind = "intrinsic" if euler.isupper() else "extrinsic"
    return f"x = {x} mm, y = {y} mm, z = {z} mm; angles ({angles})° (Euler {euler}, {kind})"


def witness_config(result: Mapping[str, Any], exact: bool) -> Mapping[str, float]:
    return result["witness"]["config"] if exact else result["witness"]


def headline(
    report: Mapping[str, Any], kinds: Mapping[str, Mapping[str, str]], euler: str
) -> dict[str, str]:
    """The worst pair of ``report`` in words: ``{"verdict", "title", "detail"}``.

    kinds : per device name, coordinate name -> joint kind (``revolute``,
        ``prismatic``, ``keyframe``); euler : the robot's Euler sequence.
    """
    results = report["results"]
    exact = report.get("mode") == "exact"
    if not results:
        return {"verdict": "none", "title": "No pair was verified.", "detail": ""}
    r = results[by_severity(results)[0]]
    multi = len({x["device"] for x in results}) > 1
    link = f"{r['device']}: {r['link']}" if multi else r["link"]
    pair = f"cable {r['cable']} × link {link}"
    config = config_text(witness_config(r, exact), kinds.get(r["device"], {}))
    mm = lambda v: number(v * 1e3, 1)  # noqa: E731
    verdict = r["verdict"]
    where = f"joints {config}" if config else "the link's only pose"
    if exact:
        where = f"platform pose {pose_text(r['witness'], euler)}; {where}"
    if verdict == "collision":
        pen = r.get("penetration") or {}
        depth = float(pen.get("depth_m", 0.0))
        clear_by = float(pen.get("clear_by_m", depth + float(r["margin_m"])))
        title = (
            f"Collision: cable {r['cable']} hits {link}, penetrating {mm(depth)} mm "
            f"(move it {mm(clear_by)} mm to clear the {mm(r['margin_m'])} mm margin)."
        )
    elif verdict == "contact":
        title = (
            f"Possible contact: {link} enters the span of cable {r['cable']} "
            f"(distance {mm(r['upper_m'])} mm, margin {mm(r['margin_m'])} mm); exact mode "
            "settles whether the cable itself is hit."
        )
    elif verdict in ("undecided", "uncertified"):
        title = (
            f"Not settled: {pair} is {verdict}; its distance lies in "
            f"[{mm(r['lower_m'])}, {mm(r['upper_m'])}] mm."
        )
    else:
        title = (
            f"All clear. Closest: {pair}, clear by at least {mm(r['lower_m'])} mm "
            f"(certified lower bound; margin {mm(r['margin_m'])} mm)."
        )
    return {"verdict": verdict, "title": title, "detail": f"At the witness: {where}."}
