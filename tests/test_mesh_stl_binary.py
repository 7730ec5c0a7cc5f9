"""Binary STL read without trimesh (`cablespan.geometry.io.mesh_files.binary_stl`): the
same vertices and faces, bit for bit, as trimesh's own reader gives `load_mesh`, on the
shipped stabilizer's arms and on a registry package's STL meshes (example-robot-data's
UR5); ASCII STL and inconsistent lengths still go to trimesh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.geometry.io.mesh_files import binary_stl, load_mesh, merge_identical_vertices
from support.robot_packages import ROBOTS

import cablespan

STABILIZER = Path(cablespan.geometry.__file__).parent / "data" / "stabilizer"
UR5_MESHES = ROBOTS / "ur_description" / "meshes" / "ur5" / "collision"
FILES = sorted(STABILIZER.glob("*.stl")) + sorted(UR5_MESHES.glob("*.stl"))


def trimesh_read(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    import io

    loaded = trimesh.load(io.BytesIO(data), file_type="stl", force="mesh", process=False)
    return np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces, np.int64)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_binary_stl_reads_what_trimesh_reads(path):
    data = path.read_bytes()
    ours = binary_stl(data)
    assert ours is not None  # these files are binary STL
    v, f = trimesh_read(data)
    assert ours.vertices.dtype == np.float64 and ours.faces.dtype == np.int64
    np.testing.assert_array_equal(ours.vertices, v)
    np.testing.assert_array_equal(ours.faces, f)
    # and load_mesh (merged vertices, metres) is what trimesh's read merges to
    mv, mf = load_mesh(data, "stl", "m")
    tv, tf = merge_identical_vertices(v, f)
    np.testing.assert_array_equal(mv, tv)
    np.testing.assert_array_equal(mf, tf)
    assert mf.shape[0] == len(data[84:]) // 50


def test_ascii_and_truncated_stl_are_left_to_trimesh():
    tri = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    ascii_stl = trimesh.exchange.stl.export_stl_ascii(tri).encode()
    assert binary_stl(ascii_stl) is None
    v, f = load_mesh(ascii_stl, "stl", "mm")
    np.testing.assert_array_equal(v, [[0, 0, 0], [1e-3, 0, 0], [0, 1e-3, 0]])
    np.testing.assert_array_equal(f, [[0, 1, 2]])
    binary = trimesh.exchange.stl.export_stl(tri)
    assert binary_stl(binary) is not None
    assert binary_stl(binary[:-1]) is None  # a length that does not match the count
