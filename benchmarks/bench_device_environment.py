"""Benchmark: device links and the platform's body against the environment
(docs/interference.md §9), the triangles' exact attained value (§9.1) beside the
vertices' (the check of commit BASELINE, loaded from git) in the same run.

Run: .venv/bin/python benchmarks/bench_device_environment.py [--repeats N]

* the UR5 scene of tests/test_interference_arms.py: example-robot-data's UR5 under
  CoGiRo's platform, every joint ±3° about its home, a 0.2 × 0.2 × 0.1 m workspace with
  ±2° of tilt, against a floor, a table and a post, 1,500 boxes a pair;
* the stabilizer scene of bench_interference.py --scene: the stabilizer's 3 links over
  their full turns against examples/cogiro_frame.json, CoGiRo's default workspace; and
  the same with the frame's boxes as 12-triangle meshes and the platform body of
  examples/cogiro_platform_body.json as a fourth body (mesh against mesh);
* the face and edge contacts of tests/test_device_environment_faces.py (a rolled bar's
  edge over a capsule and over a box, a plate over a coarse hill), to 1 mm with
  ``close_intervals`` and at a margin inside the true minimum: interval, verdict, nodes.

Each time is the best of ``--repeats`` rounds, each round running both versions in turn; the machine
reference (2 million pure-Python steps) and the load average are printed before and
after. Writes benchmarks/results/device_environment.json. Nothing fails on a slow
machine.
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

import numpy as np  # noqa: E402
from cablespan.geometry.interference.device_environment import (  # noqa: E402
    check_device_environment,
)
from cablespan.geometry.interference.environment import environment_from_dict  # noqa: E402
from cablespan.geometry.interference.meshes import box_mesh  # noqa: E402
from cablespan.geometry.io.device_document import device_from_dict  # noqa: E402
from cablespan.geometry.model.sweep import JointSweep  # noqa: E402
from cablespan.geometry.model.workspace import Workspace  # noqa: E402
from machine import machine  # noqa: E402 (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # support.robot_packages, support.scenes
sys.path.insert(0, str(ROOT / "examples"))  # stabilizer
# The check before the triangles' attained value (docs/interference.md §9.1).
BASELINE = "183ba42"


def baseline_check():
    """check_device_environment of commit BASELINE, loaded from git."""
    text = subprocess.run(
        ["git", "show", f"{BASELINE}:geometry/interference/device_environment.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "baseline_device_environment.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("baseline_device_environment", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module.check_device_environment


def ur5_scene():
    from support.robot_packages import ARMS, arm_sweep
    from support.scenes import cogiro

    robot, _ = cogiro()
    full = arm_sweep("ur5", "home30")
    home, half = np.array(ARMS["ur5"][1]), np.deg2rad(3.0)
    sweep = JointSweep(
        full.device, (np.maximum(full.lower, home - half), np.minimum(full.upper, home + half))
    )
    env = environment_from_dict(
        {
            "units": "m",
            "boxes": [
                {"name": "floor", "center": [0.0, 0.0, -0.05], "half_size": [5.0, 5.0, 0.05]},
                {"name": "table", "center": [0.5, 0.0, 0.2], "half_size": [0.3, 0.4, 0.2]},
            ],
            "capsules": [
                {"name": "post", "start": [-0.6, 0.5, 0.0], "end": [-0.6, 0.5, 2.0], "radius": 0.05}
            ],
        }
    )
    ws = Workspace(
        np.array([-0.1, -0.1, 1.0]),
        np.array([0.1, 0.1, 1.1]),
        np.deg2rad([-2.0] * 3),
        np.deg2rad([2.0] * 3),
    )
    return dict(robot=robot, workspace=ws, environment=env, sweep=sweep, max_nodes=1500)


def stabilizer_scene(meshed: bool = False):
    """The stabilizer against the frame; ``meshed``: the frame's boxes as 12-triangle
    meshes (capsules kept) and the platform body of examples/cogiro_platform_body.json
    checked too."""
    import stabilizer
    from cablespan.geometry.interference.meshes import mesh_from_dict
    from support.scenes import cogiro

    from cablespan.loaders import default_workspace

    robot, _ = cogiro()
    doc = json.loads((ROOT / "examples/cogiro_frame.json").read_text())
    frame = environment_from_dict(doc)
    sweep = JointSweep(stabilizer.stabilizer_device())
    scene = dict(robot=robot, workspace=default_workspace(), environment=frame, sweep=sweep)
    if meshed:
        meshes = [
            box_mesh(n, frame.lo[k], frame.hi[k]).to_dict()
            for k, n in enumerate(frame.names)
            if frame.kinds[k] == "box"
        ]
        doc = {**{k: v for k, v in doc.items() if k != "boxes"}, "meshes": meshes}
        body = json.loads((ROOT / "examples/cogiro_platform_body.json").read_text())
        scene["environment"] = environment_from_dict(doc)
        scene["platform_body"] = mesh_from_dict(body, "body", "platform body")
    return scene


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
            "range_deg": [44, 46],
        }
    ],
}
HILL = {
    "name": "hill",
    "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [0, 0, 0.2]],
    "faces": [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
    "solid": False,
}


def face_scenes():
    """(name, keyword arguments, true minimum, a margin inside it) of the contact cases."""
    from support.scenes import cogiro

    robot, _ = cogiro()
    bar = JointSweep(device_from_dict(BAR))
    bar_ws = Workspace(
        np.array([0.0, -0.02, 1.0]), np.array([0.0, 0.02, 1.02]), np.zeros(3), np.zeros(3)
    )
    lowest = 1.0 - 0.3 - 0.05 * np.sqrt(2.0)
    beam = {"name": "beam", "start": [0.0, -1.0, 0.48], "end": [0.0, 1.0, 0.48], "radius": 0.05}
    block = {"name": "block", "center": [0.0, 0.0, 0.265], "half_size": [0.05, 1.0, 0.265]}
    plate = box_mesh("plate", np.array([-0.25, -0.25, -0.32]), np.array([0.25, 0.25, -0.3]))
    plate_ws = Workspace(
        np.array([-0.02, -0.02, 0.6]), np.array([0.02, 0.02, 0.62]), np.zeros(3), np.zeros(3)
    )
    common = dict(robot=robot, tolerance_m=1e-3, max_nodes=3000)
    return [
        (
            "bar edge × capsule",
            dict(common, workspace=bar_ws, sweep=bar,
                 environment=environment_from_dict({"units": "m", "capsules": [beam]})),
            lowest - 0.53,
            0.12,
        ),
        (
            "bar edge × box face",
            dict(common, workspace=bar_ws, sweep=bar,
                 environment=environment_from_dict({"units": "m", "boxes": [block]})),
            lowest - 0.53,
            0.12,
        ),
        (
            "plate face × hill peak",
            dict(common, workspace=plate_ws, sweep=None, platform_body=plate,
                 environment=environment_from_dict({"units": "m", "meshes": [HILL]})),
            0.08,
            0.1,
        ),
    ]  # fmt: skip


def interleaved(fns, repeats):
    """Run each of fns in turn, ``repeats`` rounds (so that a change of load hits them
    alike): for each, its last result and its best time."""
    best, out = [np.inf] * len(fns), [None] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            out[i] = fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return list(zip(out, best, strict=True))


def summary(result) -> dict:
    return {
        "nodes": result.nodes,
        "counts": result.counts(),
        "pairs": [
            [p.first, p.second, p.verdict, p.lower_m, p.upper_m, bool(p.closed)]
            for p in result.pairs
        ],
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks/results/device_environment.json"
    )
    args = parser.parse_args(argv)
    before = machine()
    print(f"machine reference {before['reference_loop_s']:.3f} s, load {before['load_average']}")
    old = baseline_check()
    versions = (("baseline " + BASELINE, old), ("this tree", check_device_environment))
    out: dict = {"machine_before": before, "baseline": BASELINE, "scenes": {}, "faces": []}
    scenes = (
        ("ur5", ur5_scene()),
        ("stabilizer", stabilizer_scene()),
        ("stabilizer+body, meshed frame", stabilizer_scene(meshed=True)),
    )
    for label, scene in scenes:
        for fn in (old, check_device_environment):  # warm both (numba, caches)
            fn(**scene)
        rows = {}
        timed = interleaved(
            [lambda fn=fn, scene=scene: fn(**scene) for _, fn in versions], args.repeats
        )
        for (name, _fn), (result, seconds) in zip(versions, timed, strict=True):
            rows[name] = {"seconds": seconds, **summary(result)}
            print(f"{label:30s} {name:18s} {seconds:6.2f} s  {result.nodes:6d} nodes  "
                  f"{result.counts()}")  # fmt: skip
        changed = [
            (a[0], a[1], a[2], b[2], a[4], b[4])
            for a, b in zip(*(rows[n]["pairs"] for n, _ in versions), strict=True)
            if a[2] != b[2] or abs(a[4] - b[4]) > 1e-6
        ]
        for c in changed:
            print(f"    {c[0]} × {c[1]}: {c[2]} → {c[3]}, attained {c[4]:.6g} → {c[5]:.6g} m")
        out["scenes"][label] = {**rows, "changed": changed}
    for name, kwargs, truth, margin in face_scenes():
        row = {"scene": name, "true_minimum_m": truth, "margin_m": margin}
        for vname, fn in versions:
            closing = fn(**kwargs, margin_m=0.0, close_intervals=True)
            deciding = fn(**kwargs, margin_m=margin)
            p, q = closing.pairs[0], deciding.pairs[0]
            row[vname] = {
                "close": [p.lower_m, p.upper_m, bool(p.closed), closing.nodes, p.verdict],
                "margin": [q.verdict, deciding.nodes, q.lower_m, q.upper_m],
            }
            print(f"{name:24s} {vname:18s} to 1 mm: [{p.lower_m:.4f}, {p.upper_m:.4f}] m, "
                  f"closed {p.closed}, {closing.nodes} nodes; margin {margin} m: {q.verdict} "
                  f"({deciding.nodes} nodes)")  # fmt: skip
        out["faces"].append(row)
    out["machine_after"] = machine()
    print(
        f"machine reference {out['machine_after']['reference_loop_s']:.3f} s, "
        f"load {out['machine_after']['load_average']}"
    )
    args.output.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
