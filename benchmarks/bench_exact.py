"""Benchmark: exact verdicts for CoGiRo with the shipped stabilizer.

Run: .venv/bin/python benchmarks/bench_exact.py [--quick]

On the same machine and run:

* decide: `verify_exact` on every (cable, arm) pair (span mode first, then the
  joint workspace × joint branch and bound on the 6 span contacts); time, nodes
  and verdicts. Target: <= 2 s for the whole device.
* clearance: `verify_exact(clearance=True)` on every pair, the certified interval
  [lower, upper] of the true minimal clearance per pair and per cable.
* sampling baseline with the same time budget as the clearance run: random
  platform poses × random arm angles, the FCL capsule-against-mesh distance of
  every cable against every arm (the direct way without spans). It can only give
  an upper bound on the minimum; we report how far above the certified lower
  bound it stays.

Writes benchmarks/results/exact.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "examples"))

import trimesh  # noqa: E402
from stabilizer import stabilizer_device  # noqa: E402

from geometry import fcl_adapter  # noqa: E402
from geometry.device import Device, make_link  # noqa: E402
from geometry.exact import ExactOptions, verify_exact  # noqa: E402
from geometry.robot import robot_from_dict  # noqa: E402
from geometry.spans import compute_spans  # noqa: E402
from geometry.sweep import JointSweep  # noqa: E402
from geometry.workspace import workspace_from_dict  # noqa: E402


def finned(device: Device) -> Device:
    """The stabilizer with a box fin added to every arm: non-convex links (the fin
    stands off the capsule's side near its tip), so exact mode bounds them piece by
    piece instead of through their hulls."""
    links = []
    for link in device.links:
        mesh = trimesh.Trimesh(link.vertices, link.triangles)
        lo, hi = mesh.bounds
        width = float(hi[1] - lo[1])
        fin = trimesh.creation.box(extents=(0.5 * width, 3.0 * width, 0.5 * width))
        fin.apply_translation([hi[0] - width, 1.5 * width, 0.0])
        both = trimesh.util.concatenate([mesh, fin])
        links.append(make_link(link.name, both.vertices, both.faces))
    return Device(device.name + "-finned", tuple(links), device.joints)


def sampling_baseline(robot, workspace, sweep, budget_s: float, seed: int = 0) -> dict:
    """Random poses × configurations for `budget_s` seconds: per (cable, arm) the
    smallest FCL capsule distance seen, converted to the cable axis (+ radius; 0 for
    a contact)."""
    rng = np.random.default_rng(seed)
    links = [
        fcl_adapter.collision_object(fcl_adapter.mesh(lk.vertices, lk.triangles))
        for lk in sweep.device.links
    ]
    n_c, n_l = robot.n_cables, len(links)
    best = np.full((n_c, n_l), np.inf)
    poses = queries = 0
    deadline = time.perf_counter() + budget_s
    while time.perf_counter() < deadline:
        p = rng.uniform(workspace.position_min, workspace.position_max)
        th = rng.uniform(workspace.angle_min, workspace.angle_max)
        q = rng.uniform(sweep.lower, sweep.upper)[None]
        rot = robot.euler.matrices(th[None])[0]
        ends = (robot.base_anchors - p) @ rot  # A_i = Rᵀ(a_i − p)
        tfs = sweep.link_transforms(q)[0]
        for ell, obj in enumerate(links):
            fcl_adapter.set_transform(obj, tfs[ell])
        for i in range(n_c):
            cable = fcl_adapter.capsule_between(robot.platform_anchors[i], ends[i], robot.radii[i])
            for ell, obj in enumerate(links):
                d = fcl_adapter.distance(cable, obj)[0]
                d = d + robot.radii[i] if d >= 0 else 0.0  # FCL reports contact as < 0
                best[i, ell] = min(best[i, ell], d)
                queries += 1
        poses += 1
    return {"poses": poses, "queries": queries, "best": best}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="decide only, no clearance run")
    parser.add_argument("--clearance-tolerance", type=float, default=1e-4, metavar="METRES")
    parser.add_argument("--clearance-nodes", type=int, default=200_000)
    args = parser.parse_args()
    data = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
    robot = robot_from_dict(data)
    workspace = workspace_from_dict(data["default_workspace"])
    spans = compute_spans(robot, workspace)
    sweep = JointSweep(stabilizer_device())
    verify_exact(spans, sweep, ExactOptions())  # warm up (FCL, numba in span mode)

    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        decide = verify_exact(spans, sweep, ExactOptions())
        times.append(time.perf_counter() - t0)
    t_decide = min(times)
    print(f"decide: {t_decide:.3f} s for {len(decide.pairs)} pairs, {decide.nodes} nodes")
    print(f"  span mode alone: {decide.span.elapsed_s:.3f} s; verdicts {decide.counts()}")
    header = f"{'cable':5s} {'arm':6s} {'span':8s} {'exact':9s} {'lower mm':>10s} {'nodes':>6s}"
    print(header)
    for p in decide.pairs:
        if p.span_verdict != "clear":
            print(
                f"{p.cable:5s} {p.link:6s} {p.span_verdict:8s} {p.verdict:9s} "
                f"{p.lower_m * 1e3:10.3f} {p.nodes:6d}"
            )
    out = {
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "robot": robot.name,
        "device": sweep.device.name,
        "triangles_per_arm": [int(lk.triangles.shape[0]) for lk in sweep.device.links],
        "decide": {
            "seconds_best_of_3": t_decide,
            "span_seconds": decide.span.elapsed_s,
            "nodes": decide.nodes,
            "verdicts": decide.counts(),
            "pairs": [
                {
                    "cable": p.cable,
                    "link": p.link,
                    "span_verdict": p.span_verdict,
                    "verdict": p.verdict,
                    "lower_m": p.lower_m,
                    "upper_m": p.upper_m,
                    "nodes": p.nodes,
                }
                for p in decide.pairs
            ],
        },
    }
    if not args.quick:
        opts = ExactOptions(
            clearance=True,
            tolerance_m=args.clearance_tolerance,
            max_nodes=args.clearance_nodes,
            time_limit_s=600.0,
        )
        t0 = time.perf_counter()
        clear = verify_exact(spans, sweep, opts)
        t_clear = time.perf_counter() - t0
        base = sampling_baseline(robot, workspace, sweep, t_clear)
        longer = sampling_baseline(robot, workspace, sweep, 10 * t_clear, seed=1)
        names = list(robot.names)
        links = [lk.name for lk in sweep.device.links]
        print(
            f"\nclearance (tolerance {args.clearance_tolerance * 1e3:g} mm, at most "
            f"{args.clearance_nodes} nodes per pair): {t_clear:.1f} s, {clear.nodes} nodes"
        )
        print(
            f"sampling, same {t_clear:.1f} s: {base['poses']} poses × configurations, "
            f"{base['queries']} FCL capsule distances; 10× longer: {longer['poses']} poses"
        )
        print(
            f"{'cable':5s} {'arm':6s} {'lower mm':>10s} {'upper mm':>10s} {'width mm':>9s} "
            f"{'sampled mm':>11s} {'above':>8s} {'10× mm':>10s} {'above':>8s}"
        )
        per_cable = []
        for i, name in enumerate(names):
            pairs = [p for p in clear.pairs if p.cable == name]
            lower = min(p.lower_m for p in pairs)
            upper = min(p.upper_m for p in pairs)
            sampled = float(base["best"][i].min())
            sampled_10 = float(longer["best"][i].min())
            closest = min(pairs, key=lambda p: p.upper_m).link
            per_cable.append(
                {
                    "cable": name,
                    "lower_m": lower,
                    "upper_m": upper,
                    "closest_arm": closest,
                    "sampled_m": sampled,
                    "sampled_above_lower_m": sampled - lower,
                    "sampled_10x_m": sampled_10,
                    "sampled_10x_above_lower_m": sampled_10 - lower,
                    "pairs_closed": sum(p.upper_m - p.lower_m <= opts.tolerance_m for p in pairs),
                }
            )
            print(
                f"{name:5s} {closest:6s} {lower * 1e3:10.3f} {upper * 1e3:10.3f} "
                f"{(upper - lower) * 1e3:9.3f} {sampled * 1e3:11.3f} "
                f"{(sampled - lower) * 1e3:8.2f} {sampled_10 * 1e3:10.3f} "
                f"{(sampled_10 - lower) * 1e3:8.2f}"
            )
        out["clearance"] = {
            "tolerance_m": opts.tolerance_m,
            "max_nodes_per_pair": opts.max_nodes,
            "seconds": t_clear,
            "nodes": clear.nodes,
            "pairs_closed": sum(p.upper_m - p.lower_m <= opts.tolerance_m for p in clear.pairs),
            "pairs": [
                {
                    "cable": p.cable,
                    "link": p.link,
                    "lower_m": p.lower_m,
                    "upper_m": p.upper_m,
                    "nodes": p.nodes,
                    "witness_position_m": p.witness.position_m.tolist(),
                    "witness_angles_deg": p.witness.angles_deg.tolist(),
                    "witness_config_deg": np.rad2deg(p.witness.config).tolist(),
                }
                for p in clear.pairs
            ],
            "per_cable": per_cable,
        }
        out["sampling"] = {
            "seconds": t_clear,
            "poses": base["poses"],
            "queries": base["queries"],
            "poses_10x": longer["poses"],
            "per_pair_best_m": {
                f"{names[i]}/{links[ell]}": float(base["best"][i, ell])
                for i in range(len(names))
                for ell in range(len(links))
            },
        }
    if not args.quick:
        # Non-convex arms: the same device with a fin on every arm.
        fins = JointSweep(finned(sweep.device))
        t0 = time.perf_counter()
        first = verify_exact(spans, fins, ExactOptions())
        t_first = time.perf_counter() - t0
        t0 = time.perf_counter()
        again = verify_exact(spans, fins, ExactOptions())
        t_again = time.perf_counter() - t0
        opts = ExactOptions(clearance=True, tolerance_m=1e-3, max_nodes=200_000, time_limit_s=900)
        t0 = time.perf_counter()
        tight = verify_exact(spans, fins, opts)
        t_tight = time.perf_counter() - t0
        closed = sum(p.upper_m - p.lower_m <= opts.tolerance_m for p in tight.pairs)
        print(
            f"\nfinned (non-convex) arms, {fins.device.links[0].triangles.shape[0]} triangles "
            f"each: decide {t_first:.2f} s first call (builds the piece trees), "
            f"{t_again:.3f} s again, {again.nodes} nodes, {again.counts()}; clearance to "
            f"1 mm {t_tight:.1f} s, {tight.nodes} nodes, {closed}/24 pairs closed"
        )
        out["non_convex"] = {
            "triangles_per_arm": int(fins.device.links[0].triangles.shape[0]),
            "convex": [bool(lk.convex) for lk in fins.device.links],
            "decide_first_s": t_first,
            "decide_again_s": t_again,
            "decide_nodes": again.nodes,
            "verdicts": again.counts(),
            "clearance_tolerance_m": opts.tolerance_m,
            "clearance_s": t_tight,
            "clearance_nodes": tight.nodes,
            "pairs_closed": closed,
            "min_per_cable_m": {
                name: min(p.lower_m for p in tight.pairs if p.cable == name) for name in robot.names
            },
        }
        del first
    path = ROOT / "benchmarks" / "results" / "exact.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
