"""Benchmark: the device's links and the platform's body against the environment along
a trajectory (docs/trajectories.md §4.5), the triangles' exact attained value beside
the vertices' (the check of commit BASELINE, loaded from git) in the same run.

Run: .venv/bin/python benchmarks/bench_trajectory_body.py [--quick] [--repeats N]

* the body scene of bench_trajectory.py: the stabilizer's links and CoGiRo's platform
  body (examples/cogiro_platform_body.json) against its frame (examples/
  cogiro_frame.json) along the dense 1,000-waypoint loop, to its default tolerance and
  with ``close_intervals`` (20,000 nodes at most);
* the face and edge contacts of tests/test_trajectory_faces.py (a rolled bar's edge
  over a beam and over a block, a plate over a coarse hill), to 1 mm with
  ``close_intervals`` and at a margin inside the vertices' distance: interval, verdict,
  nodes.

Each time is the best of ``--repeats`` rounds, each round running both versions in
turn; the machine reference (2 million pure-Python steps) and the load average are
printed before and after. Writes benchmarks/results/trajectory_body.json. Nothing fails
on a slow machine.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from bench_trajectory import frame_documents, loop_document  # noqa: E402
from cablespan.geometry.interference.environment import environment_from_dict  # noqa: E402
from cablespan.geometry.interference.meshes import box_mesh  # noqa: E402
from cablespan.geometry.io.device_document import device_from_dict  # noqa: E402
from cablespan.geometry.io.trajectory_document import trajectory_from_dict  # noqa: E402
from cablespan.geometry.trajectory.device_environment import (  # noqa: E402
    check_device_environment,
)
from machine import machine  # noqa: E402 (benchmarks/ is on sys.path)

import cablespan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The trajectory check before the triangles' attained value.
BASELINE = "a4da6c8"

BAR = {
    "name": "bar",
    "units": "m",
    "links": [{"name": "bar", "mesh": {"box": [0.6, 0.1, 0.1]}}],
    "joints": [
        {
            "name": "roll",
            "type": "revolute",
            "parent": None,
            "child": "bar",
            "origin": {"xyz": [0, 0, -0.3]},
            "axis": [1, 0, 0],
            "range_deg": [40, 50],
        }
    ],
}
HILL = {
    "name": "hill",
    "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [0, 0, 0.2]],
    "faces": [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
    "solid": False,
}


def document(positions, angles_deg, keyframes=()):
    return {
        "interpolation": {"position": "linear", "orientation": "slerp", "joints": "linear"},
        "waypoints": [
            {"time_s": float(t), "position": p, "angles_deg": a}
            for t, (p, a) in enumerate(zip(positions, angles_deg, strict=True))
        ],
        "joint_keyframes": [{"time_s": float(t), "joints": j} for t, j in enumerate(keyframes)],
    }


def baseline_check():
    """check_device_environment of commit BASELINE, loaded from git."""
    text = subprocess.run(
        ["git", "show", f"{BASELINE}:geometry/trajectory/device_environment.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "baseline_trajectory_device_environment.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("baseline_trajectory_device_environment", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.check_device_environment


def face_scenes(robot):
    """(name, device, body, environment, trajectory, margin that splits the minimum from
    the vertices' distance, true minimum) of tests/test_trajectory_faces.py."""
    bar = device_from_dict(BAR)
    bar_doc = document(
        [[0.0, -0.02, 1.0], [0.0, 0.0, 1.0], [0.0, 0.02, 1.0]],
        [[0, 0, 0]] * 3,
        [{"roll": "44deg"}, {"roll": "46deg"}, {"roll": "44deg"}],
    )
    plate_doc = document(
        [[-0.02, -0.02, 0.62], [0.02, 0.02, 0.6], [0.02, -0.02, 0.62]],
        [[0, 0, 0], [0, 0, 10], [0, 0, 20]],
    )
    beam = {"name": "beam", "start": [0, -1, 0.48], "end": [0, 1, 0.48], "radius": 0.05}
    block = {"name": "block", "center": [0, 0, 0.265], "half_size": [0.05, 1.0, 0.265]}
    lowest = 1.0 - 0.3 - 0.05 * 2**0.5
    plate = box_mesh("plate", [-0.25, -0.25, -0.32], [0.25, 0.25, -0.3])
    tr_bar = trajectory_from_dict(bar_doc, robot, bar)
    return [
        ("bar edge × beam", bar, None, {"capsules": [beam]}, tr_bar, 0.12, lowest - 0.53),
        ("bar edge × block face", bar, None, {"boxes": [block]}, tr_bar, 0.12, lowest - 0.53),
        ("plate face × hill peak", None, plate, {"meshes": [HILL]},
         trajectory_from_dict(plate_doc, robot), 0.1, 0.08),
    ]  # fmt: skip


def timed(run, repeats: int):
    best, result = float("inf"), None
    for _ in range(repeats):
        started = time.perf_counter()
        result = run()
        best = min(best, time.perf_counter() - started)
    return best, result


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="200 waypoints instead of 1,000")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks/results/trajectory_body.json"
    )
    args = parser.parse_args(argv)
    before = machine()
    robot = cablespan.cogiro()
    device = cablespan.stabilizer().device
    doc = loop_document(device, 200 if args.quick else 1000, (3, 5, 7))
    tr = trajectory_from_dict(doc, robot, device, cablespan.default_workspace())
    env, _meshed, body = frame_documents()
    versions = (("baseline " + BASELINE, baseline_check()), ("this tree", check_device_environment))
    out: dict = {"machine_before": before, "baseline": BASELINE, "body_scene": {}, "faces": []}
    rows: dict = {name: {} for name, _ in versions}
    for _ in range(args.repeats):
        for name, check in versions:
            for label, kwargs in (
                ("default", {}),
                ("closed", {"close_intervals": True, "max_nodes": 20_000}),
            ):
                seconds, result = timed(lambda c=check, k=kwargs: c(device, body, env, tr, **k), 1)
                row = rows[name].setdefault(label, {"seconds": float("inf")})
                row["seconds"] = min(row["seconds"], seconds)
                row["nodes"] = result.nodes
                row["counts"] = result.counts()
                row["closed_pairs"] = sum(p.closed for p in result.pairs)
                row["undecided"] = sum(p.verdict == "undecided" for p in result.pairs)
    out["body_scene"] = rows
    for scene, dev, bod, env_doc, tr_f, margin, truth in face_scenes(robot):
        e = environment_from_dict({"units": "m", **env_doc})
        for name, check in versions:
            for label, kwargs in (
                ("closed", {"close_intervals": True, "max_nodes": 3000}),
                (f"margin {margin}", {"margin_m": margin, "max_nodes": 3000}),
            ):
                pair = check(dev, bod, e, tr_f, tolerance_m=1e-3, **kwargs).pairs[0]
                out["faces"].append(
                    {
                        "scene": scene,
                        "version": name,
                        "run": label,
                        "truth_m": truth,
                        "lower_m": pair.lower_m,
                        "upper_m": pair.upper_m,
                        "verdict": pair.verdict,
                        "closed": pair.closed,
                        "nodes": pair.nodes,
                    }
                )
    out["machine_after"] = machine()
    print(
        f"machine: reference loop {before['reference_loop_s']:.3f} s -> "
        f"{out['machine_after']['reference_loop_s']:.3f} s, load "
        f"{before['load_average'][0]:.1f} -> {out['machine_after']['load_average'][0]:.1f}"
    )
    for name, by in rows.items():
        for label, row in by.items():
            print(
                f"body scene, {name}, {label}: {row['seconds']:.3f} s, {row['nodes']} nodes, "
                f"{row['counts']}, closed {row['closed_pairs']}, undecided {row['undecided']}"
            )
    for f in out["faces"]:
        print(
            f"{f['scene']}, {f['version']}, {f['run']}: [{f['lower_m']:.4f}, "
            f"{f['upper_m']:.4f}] (truth {f['truth_m']:.4f}) {f['verdict']}, closed "
            f"{f['closed']}, {f['nodes']} nodes"
        )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
