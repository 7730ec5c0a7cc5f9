"""Benchmark: the trajectory checks (docs/trajectories.md) on CoGiRo with the stabilizer,
each beside a sampled check of the same question in the same run.

Run: .venv/bin/python benchmarks/bench_trajectory.py [--quick]

* the target: a 1,000-waypoint platform path (a Lissajous loop over the default
  workspace, tilting by up to ±15°) with the stabilizer's three joints keyframed on
  the same 1,000 times (3, 5 and 7 sweeps of their 360° range), every (cable, link)
  pair (24) and every pair of cables (28), certified between the waypoints;
* a sparse path: the same loop and the same joint sweeps written with 30 waypoints and
  keyframes;
* against each, the sampled check of the same question: the exact distance at the
  waypoints only, and at 10 times per interval, with the same distance kernel: its
  time, the pairs it calls clear that the certified check finds in collision, and how
  far its minimum lies above the certified lower bound;
* the checks against CoGiRo's frame (examples/cogiro_frame.json: 8 posts, 4 beams, the
  floor) and its platform body (examples/cogiro_platform_body.json) along the dense
  path: every cable against the frame as primitives and as triangle meshes (the same
  boxes, 12 triangles each), every cable against the body, the stabilizer's links and
  the body against the frame, each beside its sampled check at 10 times per interval
  (the links' sampled check is the long part: about 10 minutes under load).

Prints the machine reference (2 million pure-Python steps) and the load average
beside the figures; writes benchmarks/results/trajectory.json. Nothing here fails on
a slow machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402
from cablespan.geometry.interference.environment import environment_from_dict  # noqa: E402
from cablespan.geometry.interference.meshes import box_mesh, mesh_from_dict  # noqa: E402
from cablespan.geometry.io.trajectory_document import trajectory_from_dict  # noqa: E402
from cablespan.geometry.trajectory.cable_cable import (  # noqa: E402
    CableCableCheck,
    check_cable_cable,
)
from cablespan.geometry.trajectory.cable_link import CableLinkCheck, check_cable_link  # noqa: E402
from cablespan.geometry.trajectory.device_environment import (  # noqa: E402
    DeviceEnvironmentCheck,
    check_device_environment,
)
from cablespan.geometry.trajectory.environment import (  # noqa: E402
    CableEnvironmentCheck,
    check_environment,
)
from cablespan.geometry.trajectory.path import TimeNodes  # noqa: E402
from cablespan.geometry.trajectory.platform_body import (  # noqa: E402
    CablePlatformCheck,
    check_platform_body,
)
from machine import reference_loop_s  # noqa: E402 (benchmarks/ is on sys.path)

import cablespan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def loop_document(device, waypoints: int, turns: tuple[float, ...]) -> dict:
    """A Lissajous loop over CoGiRo's default workspace, 100 s long, tilting by up to
    ±15°, with the device's joints keyframed at the same times: each swings over its
    whole range [0, 360°] and back, ``turns[k]`` sweeps of 360° over the loop."""
    t = np.linspace(0.0, 100.0, waypoints)
    s = t / 100.0
    pos = np.stack(
        [
            1.8 * np.sin(2 * np.pi * s),
            1.3 * np.sin(4 * np.pi * s),
            2.0 + 0.8 * np.cos(2 * np.pi * s),
        ],
        axis=1,
    )
    ang = np.stack(
        [
            15 * np.sin(6 * np.pi * s),
            15 * np.cos(6 * np.pi * s),
            15 * np.sin(2 * np.pi * s),
        ],
        axis=1,
    )
    names = [device.joints[j].name for j in device.moving]
    return {
        "interpolation": {"position": "linear", "orientation": "slerp"},
        "waypoints": [
            {"time_s": float(a), "position": p.tolist(), "angles_deg": g.tolist()}
            for a, p, g in zip(t, pos, ang, strict=True)
        ],
        "joint_keyframes": [
            {
                "time_s": float(a),
                "joints": {
                    n: float(2 * np.pi * abs(np.mod(turns[k] * a / 100.0, 2.0) - 1.0))
                    for k, n in enumerate(names)
                },
            }
            for a in t
        ],
    }


def sampled(check, trajectory, per_interval: int):
    """The exact measure at ``per_interval`` times per interval of the grid (1: at the
    grid's times only, the waypoints and keyframes): per pair, its minimum."""
    b = trajectory.breaks
    m = b.shape[0] - 1
    if per_interval == 1:
        times = b.copy()
        interval = np.minimum(np.arange(b.shape[0]), m - 1)
    else:
        frac = np.arange(per_interval) / per_interval
        times = np.concatenate([(b[:-1, None] + frac * (b[1:] - b[:-1])[:, None]).ravel(), b[-1:]])
        interval = np.concatenate([np.repeat(np.arange(m), per_interval), [m - 1]])
    n_pairs = check.margins.shape[0]
    best = np.full(n_pairs, np.inf)
    for k in range(n_pairs):
        pairs = np.full(times.shape[0], k)
        nodes = TimeNodes(trajectory, interval, times, times)
        best[k] = float(check.measure(pairs, nodes).upper.min())
    return best, times.shape[0]


def compare(name, certified, minimum, margins, elapsed, evaluations) -> dict:
    """The sampled minima against the certified check with closed intervals (the true
    minimum of each pair within the tolerance)."""
    kinds = np.array([p.verdict for p in certified.pairs])
    lower = np.array([p.lower_m for p in certified.pairs])
    called_clear = minimum > margins
    missed = [
        f"{p.first}/{p.second}"
        for p, miss in zip(certified.pairs, called_clear & (kinds == "collision"), strict=True)
        if miss
    ]
    gap = minimum - lower
    return {
        "sampling": name,
        "seconds": elapsed,
        "evaluations_per_pair": evaluations,
        "collisions_found": int(np.sum(~called_clear)),
        "missed_collisions": missed,
        "largest_gap_above_certified_lower_m": float(np.max(gap)),
        "gap_pair": f"{certified.pairs[int(np.argmax(gap))].first}/"
        f"{certified.pairs[int(np.argmax(gap))].second}",
    }


def run_scene(robot, device, doc, label: str) -> dict:
    tr = trajectory_from_dict(doc, robot, device, cablespan.default_workspace())
    check_cable_link(robot, device, tr, max_nodes=10)  # warm the kernels and caches
    started = time.perf_counter()
    link = check_cable_link(robot, device, tr)
    link_s = time.perf_counter() - started
    started = time.perf_counter()
    cables = check_cable_cable(robot, tr)
    cables_s = time.perf_counter() - started
    started = time.perf_counter()
    link_closed = check_cable_link(robot, device, tr, close_intervals=True)
    link_closed_s = time.perf_counter() - started
    cables_closed = check_cable_cable(robot, tr, close_intervals=True)
    out = {
        "scene": label,
        "waypoints": tr.n_waypoints,
        "joint_keyframes": int(tr.joint_times.shape[0]),
        "grid_intervals": int(tr.breaks.shape[0] - 1),
        "cable_link": {
            "seconds": link_s,
            "counts": link.counts(),
            "nodes": link.nodes,
            "worst": link.to_dict()["worst"],
        },
        "cable_link_closed": {
            "seconds": link_closed_s,
            "nodes": link_closed.nodes,
            "open": sum(not p.closed for p in link_closed.pairs),
        },
        "cable_cable": {"seconds": cables_s, "counts": cables.counts(), "nodes": cables.nodes},
        "sampled": [],
    }
    link_check = CableLinkCheck(robot, device, tr, 0.0)
    cable_check = CableCableCheck(robot, tr, 0.0, 0.05)
    for per in (1, 10):
        name = "at the waypoints" if per == 1 else f"{per} per interval"
        started = time.perf_counter()
        minimum, n = sampled(link_check, tr, per)
        elapsed = time.perf_counter() - started
        row = compare(name, link_closed, minimum, link_check.margins, elapsed, n)
        started = time.perf_counter()
        minimum, n = sampled(cable_check, tr, per)
        elapsed = time.perf_counter() - started
        row["cable_cable"] = compare(name, cables_closed, minimum, cable_check.margins, elapsed, n)
        out["sampled"].append(row)
    return out


def frame_documents():
    """CoGiRo's frame as primitives, the same boxes as meshes (capsules kept), and
    its platform body."""
    frame = json.loads((ROOT / "examples" / "cogiro_frame.json").read_text())
    env = environment_from_dict(frame)
    meshes = [
        box_mesh(n, env.lo[k], env.hi[k]).to_dict()
        for k, n in enumerate(env.names)
        if env.kinds[k] == "box"
    ]
    meshed = {k: v for k, v in frame.items() if k != "boxes"}
    meshed["meshes"] = meshes
    body = json.loads((ROOT / "examples" / "cogiro_platform_body.json").read_text())
    return env, environment_from_dict(meshed), mesh_from_dict(body, "body", "platform body")


def run_environment(robot, device, doc) -> list[dict]:
    """The checks against the frame and the body along the path, each beside its
    sampled check at 10 times per interval."""
    tr = trajectory_from_dict(doc, robot, device, cablespan.default_workspace())
    env, meshed, body = frame_documents()
    runs = [
        ("cables × frame (primitives)", lambda: check_environment(robot, env, tr),
         lambda: CableEnvironmentCheck(robot, env, tr, 0.0, 0.05)),
        ("cables × frame (meshes)", lambda: check_environment(robot, meshed, tr),
         lambda: CableEnvironmentCheck(robot, meshed, tr, 0.0, 0.05)),
        ("cables × platform body", lambda: check_platform_body(robot, body, tr),
         lambda: CablePlatformCheck(robot, body, tr, 0.0, 0.05)),
        ("links and body × frame", lambda: check_device_environment(device, body, env, tr),
         lambda: DeviceEnvironmentCheck(device, body, env, tr, 0.0)),
    ]  # fmt: skip
    out = []
    for name, run, make in runs:
        started = time.perf_counter()
        result = run()
        seconds = time.perf_counter() - started
        closed = {
            "cables × frame (primitives)": lambda: check_environment(
                robot, env, tr, close_intervals=True
            ),
            "cables × frame (meshes)": lambda: check_environment(
                robot, meshed, tr, close_intervals=True
            ),
            "cables × platform body": lambda: check_platform_body(
                robot, body, tr, close_intervals=True
            ),
            "links and body × frame": lambda: check_device_environment(
                device, body, env, tr, close_intervals=True, max_nodes=20_000
            ),
        }[name]()
        check = make()
        started = time.perf_counter()
        minimum, n = sampled(check, tr, 10)
        elapsed = time.perf_counter() - started
        row = compare("10 per interval", closed, minimum, check.margins, elapsed, n)
        out.append(
            {
                "check": name,
                "pairs": len(result.pairs),
                "seconds": seconds,
                "counts": result.counts(),
                "nodes": result.nodes,
                "sampled": row,
            }
        )
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="200 waypoints instead of 1,000")
    parser.add_argument("--output", type=Path, default=ROOT / "benchmarks/results/trajectory.json")
    args = parser.parse_args(argv)
    robot = cablespan.cogiro()
    device = cablespan.stabilizer().device
    machine = {"load_average": list(os.getloadavg()), "reference_loop_s": reference_loop_s()}
    scenes = [
        run_scene(
            robot, device, loop_document(device, 200 if args.quick else 1000, (3, 5, 7)), "dense"
        ),
        run_scene(robot, device, loop_document(device, 30, (3, 5, 7)), "sparse"),
    ]
    dense = loop_document(device, 200 if args.quick else 1000, (3, 5, 7))
    environment = run_environment(robot, device, dense)
    machine["load_average_end"] = list(os.getloadavg())
    figures = {"machine": machine, "scenes": scenes, "environment": environment}
    print(
        f"machine: reference loop {machine['reference_loop_s']:.3f} s, load "
        f"{machine['load_average'][0]:.1f} -> {machine['load_average_end'][0]:.1f}"
    )
    for s in scenes:
        cl, cc = s["cable_link"], s["cable_cable"]
        print(
            f"{s['scene']}: {s['waypoints']} waypoints, {s['joint_keyframes']} keyframes; "
            f"cable-link {cl['seconds']:.3f} s {cl['counts']} ({cl['nodes']} nodes); "
            f"cable-cable {cc['seconds']:.3f} s {cc['counts']}; cable-link closed to 1 mm "
            f"{s['cable_link_closed']['seconds']:.3f} s ({s['cable_link_closed']['nodes']} nodes, "
            f"{s['cable_link_closed']['open']} open)"
        )
        for row in s["sampled"]:
            c2 = row["cable_cable"]
            print(
                f"  sampled {row['sampling']}: cable-link {row['seconds']:.3f} s, "
                f"{row['collisions_found']} collisions, missed {row['missed_collisions']}, "
                f"largest gap {row['largest_gap_above_certified_lower_m']:.4f} m "
                f"({row['gap_pair']}); cable-cable "
                f"{c2['seconds']:.3f} s, missed {c2['missed_collisions']}"
            )
    for e in environment:
        row = e["sampled"]
        print(
            f"{e['check']}: {e['pairs']} pairs {e['seconds']:.3f} s {e['counts']} "
            f"({e['nodes']} nodes); sampled 10 per interval {row['seconds']:.3f} s, missed "
            f"{row['missed_collisions']}, largest gap "
            f"{row['largest_gap_above_certified_lower_m']:.4f} m"
        )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
