"""Benchmark: how time grows with the size of the problem.

Run from the repository root:

    .venv/bin/python benchmarks/bench_scaling.py               # about 5 minutes
    .venv/bin/python benchmarks/bench_scaling.py --cap-s 1     # shorter points

Six curves, each varying one thing from CoGiRo's default workspace and the shipped
3-arm stabilizer: cables (8 → 64), triangles per link (10³ → 10⁶), links (3 → 30),
joints per chain (1 → 6), keyframes (10 → 10⁴) and orientation range (±5° → ±180°
about every axis). At each point: certified spans (1 µm), span-mode verify (1 mm) and
exact decide. Every call gets the time limit --cap-s (spans through the enclosure's
checkpoint, the others through their own time limit); a point that hits it, or leaves
a pair undecided, is recorded as "exceeded budget" with the time it took. Writes
benchmarks/results/scaling.json and scaling.png (matplotlib, headless Agg).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "examples"))

from cablespan.geometry.errors import BudgetExceeded  # noqa: E402
from cablespan.geometry.exact.search import ExactOptions, verify_exact  # noqa: E402
from cablespan.geometry.io.device_document import device_from_dict  # noqa: E402
from cablespan.geometry.model.device import Device, Joint, make_link  # noqa: E402
from cablespan.geometry.model.robot import robot_from_dict  # noqa: E402
from cablespan.geometry.model.sweep import JointSweep, KeyframeSweep  # noqa: E402
from cablespan.geometry.model.workspace import workspace_from_dict  # noqa: E402
from cablespan.geometry.options import DeviceLimits, VerifyOptions  # noqa: E402
from cablespan.geometry.span_mode.search import verify_spans  # noqa: E402
from cablespan.geometry.spans.span_set import compute_spans  # noqa: E402
from stabilizer import device_dict, stabilizer_device, stl_files  # noqa: E402

COGIRO = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
CURVES = {
    "cables": (8, 16, 32, 64),
    "triangles_per_link": (1_000, 10_000, 100_000, 1_000_000),
    "links": (3, 6, 12, 30),
    "joints_per_chain": (1, 2, 3, 4, 6),
    "keyframes": (10, 100, 1_000, 10_000),
    "orientation_deg": (5, 20, 45, 90, 180),
}


def robot_with(n_cables: int):
    """CoGiRo's 8 cables, copied n/8 times, each copy turned about z by a fraction of
    45° (anchors on both sides turned together)."""
    cables = []
    for c in range(n_cables):
        base = COGIRO["cables"][c % 8]
        ang = np.deg2rad(45.0 * (c // 8) / max(1, n_cables // 8))
        rz = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
        cables.append(
            {
                **base,
                "name": f"{c + 1}",
                "base_anchor": (rz @ np.asarray(base["base_anchor"])).tolist(),
                "platform_anchor": (rz @ np.asarray(base["platform_anchor"])).tolist(),
            }
        )
    return robot_from_dict({**COGIRO, "cables": cables})


def workspace_with(range_deg: float = 20.0):
    ws = dict(COGIRO["default_workspace"])
    ws["orientation"] = {"min": [-range_deg] * 3, "max": [range_deg] * 3}
    return workspace_from_dict(ws)


def box_link(name: str, centre, size: float = 0.08):
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    verts = (corners - 0.5) * size + np.asarray(centre, float)
    tris = np.array(
        [
            [0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
            [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5],
        ]
    )  # fmt: skip
    return make_link(name, verts, tris)


def translation(xyz) -> np.ndarray:
    tf = np.eye(4)
    tf[:3, 3] = xyz
    return tf


def arms_device(n_links: int) -> Device:
    """n boxes, each turning through 360° about its own vertical axis below the platform."""
    links, joints = [], []
    for j in range(n_links):
        ang = 2 * np.pi * j / n_links
        hub = [0.25 * np.cos(ang), 0.25 * np.sin(ang), -0.35]
        links.append(box_link(f"arm{j}", [0.12, 0.0, 0.0]))
        joints.append(
            Joint(f"q{j}", "revolute", None, f"arm{j}", translation(hub), np.array([0, 0, 1.0]),
                  -np.pi, np.pi)
        )  # fmt: skip
    return Device(f"arms{n_links}", tuple(links), tuple(joints))


def chain_device(n_joints: int) -> Device:
    """A serial chain of n revolute joints (axes alternating z, y), a box per link."""
    links, joints = [], []
    parent = None
    for j in range(n_joints):
        links.append(box_link(f"l{j}", [0.1, 0.0, 0.0], 0.05))
        axis = np.array([0, 0, 1.0]) if j % 2 == 0 else np.array([0, 1.0, 0])
        origin = translation([0.0, 0.0, -0.3] if parent is None else [0.1, 0.0, 0.0])
        joints.append(Joint(f"q{j}", "revolute", parent, f"l{j}", origin, axis, -0.5, 0.5))
        parent = f"l{j}"
    return Device(f"chain{n_joints}", tuple(links), tuple(joints))


def fine_stabilizer(triangles_per_arm: int) -> Device:
    """The stabilizer at any tessellation, past the parser's default cap of 200,000
    triangles per mesh (raised here for the benchmark only)."""
    files = stl_files(triangles_per_arm)
    limits = DeviceLimits(max_triangles=4_000_000, max_vertices=4_000_000)
    return device_from_dict(device_dict(), resolve=lambda spec, field: files[spec["file"]],
                            limits=limits)  # fmt: skip


def keyframe_sweep(n_keyframes: int) -> KeyframeSweep:
    """The stabilizer carried along n keyframes: a quarter turn about z and 10 cm along x."""
    dev = stabilizer_device()
    s = np.linspace(0.0, 1.0, n_keyframes)
    poses = np.repeat(np.eye(4)[None], n_keyframes, axis=0)
    ang = 0.5 * np.pi * s
    poses[:, 0, 0], poses[:, 0, 1] = np.cos(ang), -np.sin(ang)
    poses[:, 1, 0], poses[:, 1, 1] = np.sin(ang), np.cos(ang)
    poses[:, 0, 3] = 0.1 * s
    return KeyframeSweep(dev, poses, np.zeros(len(dev.joints)))


def timed(fn, cap_s: float) -> dict:
    t0 = time.perf_counter()
    try:
        out = fn()
    except BudgetExceeded as exc:
        return {"time_s": time.perf_counter() - t0, "status": "exceeded budget", "detail": str(exc)}
    elapsed = time.perf_counter() - t0
    return {"time_s": elapsed, **out(elapsed, cap_s)}


def measure(robot, ws, sweep, cap_s: float, modes=("spans", "verify", "exact")) -> dict:
    row: dict = {}
    deadline = {}

    def checkpoint():
        if time.perf_counter() > deadline["t"]:
            raise BudgetExceeded(f"spans exceeded the {cap_s:g} s cap")

    def spans_call():
        deadline["t"] = time.perf_counter() + cap_s
        s = compute_spans(robot, ws, checkpoint=checkpoint)
        row["_spans"] = s
        return lambda el, cap: {"status": "ok", "nodes": int(s.enclosure.nodes)}

    row["spans"] = timed(spans_call, cap_s)
    spans = row.pop("_spans", None)
    if spans is None or sweep is None:
        return row
    if "verify" in modes:

        def verify_call():
            v = verify_spans(spans, sweep, VerifyOptions(time_limit_s=cap_s))
            counts = {
                k: sum(p.verdict == k for p in v.pairs) for k in ("clear", "contact", "undecided")
            }
            return lambda el, cap: {
                "status": "exceeded budget" if counts["undecided"] or el >= cap else "ok",
                "verdicts": counts,
            }

        row["verify"] = timed(verify_call, cap_s)
    if "exact" in modes:

        def exact_call():
            e = verify_exact(spans, sweep, ExactOptions(time_limit_s=cap_s))
            counts = e.counts()
            return lambda el, cap: {
                "status": "exceeded budget" if counts.get("undecided", 0) or el >= cap else "ok",
                "verdicts": counts,
                "nodes": int(e.nodes),
            }

        row["exact"] = timed(exact_call, cap_s)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cap-s", type=float, default=4.0, help="time limit of every call")
    parser.add_argument("--output", type=Path, default=ROOT / "benchmarks/results/scaling.json")
    args = parser.parse_args(argv)
    cap = args.cap_s
    robot8, ws20 = robot_with(8), workspace_with(20.0)
    stab = JointSweep(stabilizer_device())
    measure(robot8, ws20, stab, cap)  # warm-up: numba kernels, FCL
    results: dict = {}
    started = time.perf_counter()
    for curve, values in CURVES.items():
        rows = []
        for x in values:
            if curve == "cables":
                row = measure(robot_with(x), ws20, stab, cap)
            elif curve == "orientation_deg":
                row = measure(robot8, workspace_with(float(x)), stab, cap)
            elif curve == "triangles_per_link":
                t0 = time.perf_counter()
                sweep = JointSweep(fine_stabilizer(x))
                build = time.perf_counter() - t0
                row = measure(robot8, ws20, sweep, cap)
                row["device_build_s"] = build
            elif curve == "links":
                row = measure(robot8, ws20, JointSweep(arms_device(x)), cap)
            elif curve == "joints_per_chain":
                row = measure(robot8, ws20, JointSweep(chain_device(x)), cap)
            else:
                row = measure(robot8, ws20, keyframe_sweep(x), cap)
            row["x"] = x
            rows.append(row)
            cells = [
                f"{m} {row[m]['time_s'] * 1e3:9.1f} ms"
                + ("" if row[m]["status"] == "ok" else " (exceeded budget)")
                for m in ("spans", "verify", "exact")
                if m in row
            ]
            print(f"{curve:<20} {x:>9,}  " + "  ".join(cells), flush=True)
        results[curve] = rows
    total = time.perf_counter() - started
    out = {
        "benchmark": "bench_scaling",
        "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "cap_s": cap,
        "total_s": total,
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "load_average_at_end": list(__import__("os").getloadavg()),
        },
        "curves": results,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    plot(results, args.output.with_suffix(".png"), cap)
    print(f"wrote {args.output} and {args.output.with_suffix('.png')} ({total:.0f} s)")
    return 0


def plot(results: dict, path: Path, cap: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, (curve, rows) in zip(axes.ravel(), results.items(), strict=True):
        for mode, colour in (("spans", "C0"), ("verify", "C1"), ("exact", "C2")):
            pts = [(r["x"], r[mode]["time_s"], r[mode]["status"]) for r in rows if mode in r]
            if not pts:
                continue
            xs, ts, _ = zip(*pts, strict=True)
            ax.plot(xs, ts, "-o", color=colour, label=mode, markersize=4)
            over = [(x, t) for x, t, s in pts if s != "ok"]
            if over:
                ax.plot(*zip(*over, strict=True), "x", color="red", markersize=9)
        ax.axhline(cap, color="grey", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(curve.replace("_", " "))
        ax.set_ylabel("time (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(title="red x: exceeded budget", fontsize=8)
    fig.suptitle(f"cablespan scaling (CoGiRo, stabilizer; every call capped at {cap:g} s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
