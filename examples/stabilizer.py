"""The example stabilizer for CoGiRo: three arms turning through 360° about platform axes.

A vibration stabilizer in the spirit of the paper's reference [5]: three rigid
arms, each turning through a full revolution about an axis fixed to the platform
(their supports are not modelled). Against CoGiRo's certified spans over its
default workspace (±20° in every Euler angle), the whole neighbourhood of the
platform lies in some span; the free room is a thin vertical slab about the
platform's y-z plane, below z ≈ −1.3 m. The three arms show the three verdicts:

* ``arm_x`` turns about the platform's x axis at (0, 0, −2.2) m: it sweeps a disc in
  the free slab and clears every span (by more than 6 cm).
* ``arm_y`` turns about the platform's y axis at (0, 0.8, −2.2) m: its disc crosses
  the slab and enters the spans of cables 1, 4, 5 and 8 over part of its turn, but
  the real cables never come near it (exact mode proves every pair clear).
* ``arm_z`` turns about the platform's x axis on a bracket above the platform's −y
  side, hub at (0.45, −0.875, 1.305) m: pointing along −y (180°) it lies across the
  path of cable 8, which leaves its top anchor b_8 = (−0.50, −0.35, 1.00) m
  towards +x and −y. It enters the spans of cables 5 and 8 only; exact mode finds
  the real collision with cable 8 (already at the nominal pose) and proves cable 5
  clear.

Arms are convex capsules (a cylinder with hemispherical ends, the hub at the
centre of one end), stored as binary STL in millimetres. STL holds float32, so
the generator rounds the points to float32 millimetres first and triangulates
their exact convex hull: the loaded mesh is its own hull and takes verification's
fast convex path.

Usage::

    python examples/stabilizer.py [DIRECTORY] [--triangles N]   # write device.json + STLs
    python examples/stabilizer.py --check                         # print sampled clearances

``stabilizer_device(triangles_per_arm)`` builds the same device in memory, through
the same STL bytes and the same parser, for benchmarks (about 1,000 to 20,000
triangles per arm).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cablespan.geometry.io.device_document import device_from_dict  # noqa: E402
from cablespan.geometry.io.mesh_files import export_mesh  # noqa: E402
from cablespan.geometry.model.device import Device  # noqa: E402

SHIPPED_DIRECTORY = ROOT / "geometry" / "data" / "stabilizer"
SHIPPED_TRIANGLES = 1280  # per arm, in the STL files of SHIPPED_DIRECTORY


@dataclass(frozen=True)
class Arm:
    """One arm: a capsule from the hub along the link's +x axis.

    hub_mm : joint origin in the platform frame; rpy_deg : joint frame orientation
    (URDF roll-pitch-yaw); the joint turns about the joint frame's z axis.
    """

    name: str
    joint: str
    hub_mm: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    length_mm: float
    radius_mm: float


ARMS = (
    # joint z along platform x (Ry 90°): the arm sweeps the platform's y-z plane
    Arm("arm_x", "spin_x", (0.0, 0.0, -2200.0), (0.0, 90.0, 0.0), 550.0, 40.0),
    # joint z along platform −y (Rx 90°): the arm sweeps a plane parallel to x-z
    Arm("arm_y", "spin_y", (0.0, 800.0, -2200.0), (90.0, 0.0, 0.0), 500.0, 40.0),
    # joint z along platform −x (Rz 90° · Rx −90°): the arm sweeps the plane x = 0.45 m,
    # pointing along platform +y at 0° and along −y, across cable 8, at 180°
    Arm("arm_z", "spin_z", (450.0, -875.0, 1305.0), (-90.0, 0.0, 90.0), 250.0, 25.0),
)


def resolution(triangles_per_arm: int) -> tuple[int, int]:
    """(segments around, rings per hemispherical cap) giving about that many
    triangles: the hull has 4 · around · rings triangles."""
    if triangles_per_arm < 64:
        raise ValueError("triangles_per_arm must be at least 64")
    rings = max(2, round(np.sqrt(triangles_per_arm / 12.0)))
    around = max(8, round(triangles_per_arm / (4 * rings)))
    return around, rings


def capsule_points(length: float, radius: float, around: int, rings: int) -> np.ndarray:
    """(2 + 2·rings·around, 3) float64 points on the capsule from (0,0,0) to (length,0,0).

    Each cap has ``rings`` latitude circles (the last one on its equator) and a pole.
    """
    polar = np.arange(1, rings + 1) * (np.pi / 2) / rings
    phi = np.arange(around) * (2 * np.pi / around)
    ring_r = radius * np.sin(polar)
    ring_x = radius * np.cos(polar)
    yz = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    pts = [np.array([[-radius, 0.0, 0.0]])]
    for x, r in zip(-ring_x, ring_r, strict=True):  # hub cap, pole to equator
        pts.append(np.column_stack([np.full(around, x), r * yz]))
    for x, r in zip(length + ring_x[::-1], ring_r[::-1], strict=True):  # tip cap
        pts.append(np.column_stack([np.full(around, x), r * yz]))
    pts.append(np.array([[length + radius, 0.0, 0.0]]))
    return np.concatenate(pts)


def convex_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of ``points`` as an outward-oriented triangle mesh.

    Returns (vertices, triangles) with the hull's vertices only. Raises if some
    point is not a hull vertex (the arm generators never produce such points).
    """
    hull = ConvexHull(points)
    if hull.vertices.shape[0] != points.shape[0]:
        raise RuntimeError("every generated point must be a vertex of the hull")
    tris = hull.simplices.copy()
    v = points
    normal = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    tris[flip] = tris[flip][:, ::-1]
    order = np.lexsort(np.sort(tris, axis=1).T[::-1])  # canonical order, same bytes each run
    return v, np.ascontiguousarray(tris[order], dtype=np.int64)


def arm_mesh_mm(arm: Arm, triangles_per_arm: int) -> tuple[np.ndarray, np.ndarray]:
    """(vertices mm, float32-exact; triangles) of one arm, its own convex hull."""
    around, rings = resolution(triangles_per_arm)
    pts = capsule_points(arm.length_mm, arm.radius_mm, around, rings)
    pts = pts.astype(np.float32).astype(np.float64)  # what a binary STL stores
    return convex_mesh(pts)


def device_dict() -> dict:
    """device.json: the three arms, each referencing ``<arm name>.stl`` in millimetres."""
    return {
        "name": "cogiro-stabilizer",
        "description": (
            "Example vibration stabilizer for CoGiRo (cablespan examples/stabilizer.py): "
            "three capsule arms turning through 360 degrees about axes fixed to the "
            "platform. arm_x (hub 2.2 m below the platform) clears every span of the "
            "default workspace; arm_y (hub 2.2 m below) enters spans 1, 4, 5 and 8 over "
            "part of its turn but never meets a real cable; arm_z (on a bracket above "
            "the platform's -y side) enters spans 5 and 8 and is hit by cable 8."
        ),
        "units": "mm",
        "links": [
            {"name": arm.name, "mesh": {"file": f"{arm.name}.stl", "units": "mm"}} for arm in ARMS
        ],
        "joints": [
            {
                "name": arm.joint,
                "type": "revolute",
                "parent": None,
                "child": arm.name,
                "origin": {"xyz": list(arm.hub_mm), "rpy_deg": list(arm.rpy_deg)},
                "axis": [0, 0, 1],
                "range_deg": [0, 360],
            }
            for arm in ARMS
        ],
        "sweep": {"type": "joints"},
    }


def stl_files(triangles_per_arm: int = SHIPPED_TRIANGLES) -> dict[str, bytes]:
    """{file name: binary STL bytes (mm)} of every arm."""
    out = {}
    for arm in ARMS:
        v_mm, tris = arm_mesh_mm(arm, triangles_per_arm)
        out[f"{arm.name}.stl"] = export_mesh(v_mm * 1e-3, tris, "stl", units="mm")
    return out


def write_stabilizer(directory: str | Path, triangles_per_arm: int = SHIPPED_TRIANGLES) -> Path:
    """Write device.json and the arm STL files into ``directory``; return device.json's path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    for name, data in stl_files(triangles_per_arm).items():
        (directory / name).write_bytes(data)
    path = directory / "device.json"
    path.write_text(json.dumps(device_dict(), indent=2) + "\n")
    return path


def stabilizer_device(triangles_per_arm: int = SHIPPED_TRIANGLES) -> Device:
    """The stabilizer as an in-memory Device at the given tessellation.

    It goes through the same STL bytes and device parser as the shipped files, so
    ``stabilizer_device(SHIPPED_TRIANGLES)`` equals the shipped device.
    """
    files = stl_files(triangles_per_arm)

    def resolve(spec: dict, field: str) -> bytes:
        return files[spec["file"]]

    return device_from_dict(device_dict(), resolve=resolve)


def sampled_clearances(device: Device, samples: int = 3600) -> dict[str, dict[str, dict]]:
    """Dense sampling of each arm's angle against CoGiRo's certified default spans.

    For every arm and cable: the smallest exact distance from an arm vertex to the
    span over ``samples`` angles (0 when a vertex is inside), the largest face-plane
    excess max_k (n_k·x − o_k) of the nearest vertex (a lower bound on its distance),
    and the fraction of angles at which some vertex lies in the span. Sampling is
    not a proof: verification certifies these numbers.
    """
    from cablespan.geometry.kernels.distance import closest_point_on_polyhedron
    from cablespan.geometry.model.robot import robot_from_dict
    from cablespan.geometry.model.sweep import JointSweep
    from cablespan.geometry.model.workspace import workspace_from_dict
    from cablespan.geometry.spans.span_set import compute_spans

    data = json.loads((ROOT / "geometry" / "data" / "cogiro.json").read_text())
    spans = compute_spans(robot_from_dict(data), workspace_from_dict(data["default_workspace"]))
    sweep = JointSweep(device)
    angles = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    out: dict[str, dict[str, dict]] = {}
    for li, link in enumerate(device.links):
        col = sweep.names.index(device.joints[device.joint_of_link[li]].name)
        q = np.zeros((samples, len(sweep.names)))
        q[:, col] = angles
        tfs = sweep.link_transforms(q)[:, li]
        pts = link.hull_vertices @ tfs[:, :3, :3].transpose(0, 2, 1) + tfs[:, None, :3, 3]
        per_cable = {}
        for ci, poly in enumerate(spans.polyhedra):
            excess = np.max(pts @ poly.normals.T - poly.offsets, axis=2)  # (samples, H)
            inside = np.any(excess <= 0.0, axis=1)
            a, v = np.unravel_index(int(np.argmin(excess)), excess.shape)
            tris = poly.triangles()
            best = np.inf
            # exact distances of the 64 vertices with the smallest plane excess
            for flat in np.argsort(excess, axis=None)[:64]:
                s, h = np.unravel_index(int(flat), excess.shape)
                _, d = closest_point_on_polyhedron(
                    pts[s, h], poly.vertices, tris, poly.normals, poly.offsets
                )
                best = min(best, d)
            per_cable[spans.robot.names[ci]] = {
                "min_vertex_distance_m": float(best),
                "min_plane_excess_m": float(max(excess[a, v], 0.0)),
                "angle_deg_at_min": float(np.rad2deg(angles[a])),
                "inside_fraction": float(np.mean(inside)),
            }
        out[link.name] = per_cable
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("directory", nargs="?", default=str(SHIPPED_DIRECTORY))
    parser.add_argument("--triangles", type=int, default=SHIPPED_TRIANGLES)
    parser.add_argument("--check", action="store_true", help="print sampled clearances")
    args = parser.parse_args(argv)
    if args.check:
        device = stabilizer_device(args.triangles)
        table = sampled_clearances(device)
        for arm, per_cable in table.items():
            for cable, row in per_cable.items():
                print(
                    f"{arm:6s} cable {cable}: min vertex distance "
                    f"{row['min_vertex_distance_m']:.4f} m (plane bound "
                    f"{row['min_plane_excess_m']:.4f}) at {row['angle_deg_at_min']:6.1f} deg, "
                    f"inside over {100 * row['inside_fraction']:5.1f}% of the turn"
                )
        return 0
    path = write_stabilizer(args.directory, args.triangles)
    print(
        f"wrote {path} and {len(ARMS)} arm meshes of {4 * np.prod(resolution(args.triangles))} "
        "triangles"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
