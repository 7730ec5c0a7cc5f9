"""Exact mode's rounds, budgets, labels and workers, and the ball tree of the
segment–mesh distance: each against an independent computation (tests/oracle.py,
sampled poses × configurations) or against the serial run."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from oracle import segment_mesh_distance
from test_exact import check_witness
from test_exact_bounds import cogiro, scipy_ends

from geometry.device import make_link
from geometry.distance import segments_tree_nearest
from geometry.errors import InputError
from geometry.exact import ExactOptions, verify_exact
from geometry.pieces import piece_tree
from geometry.spans import compute_spans
from geometry.sweep import JointSweep
from geometry.verify import LinkGeometry


@pytest.fixture(scope="module")
def stabilizer():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    from stabilizer import stabilizer_device

    robot, ws = cogiro()
    return robot, ws, compute_spans(robot, ws), JointSweep(stabilizer_device())


def test_tree_nearest_matches_the_oracle_on_every_subtree():
    """The ball tree's culling never skips the nearest triangle: from any node of the
    tree, the distance equals the brute-force minimum over that node's triangles."""
    rng = np.random.default_rng(3)
    meshes = [
        trimesh.creation.capsule(height=0.3, radius=0.03, count=[12, 12]),
        trimesh.creation.annulus(r_min=0.1, r_max=0.2, height=0.05, sections=24),
        trimesh.creation.icosphere(subdivisions=2, radius=0.2),
    ]
    for mesh in meshes:
        link = make_link("m", mesh.vertices, mesh.faces)
        tree = piece_tree(LinkGeometry(link))
        n_nodes = tree.tri_start.shape[0]
        assert n_nodes == 2 * link.triangles.shape[0] - 1
        k = 120
        p0 = rng.uniform(-0.5, 0.5, (k, 3))
        p1 = p0 + rng.normal(size=(k, 3)) * rng.choice([0.0, 0.05, 1.0], (k, 1))
        p1[: k // 5] = -p0[: k // 5]  # through the middle
        roots = rng.integers(0, n_nodes, k)
        roots[: k // 3] = 0
        args = (
            p0,
            p1,
            link.vertices,
            tree.triangles,
            tree.centroids,
            tree.radii,
            tree.tri_start,
            tree.tri_stop,
            tree.node_children,
            tree.node_centre,
            tree.node_radius,
            roots,
        )
        none = np.full(k, -1, dtype=np.int64)
        d, s_pt, m_pt, tri = segments_tree_nearest(*args, none)
        for j in range(k):
            tris = tree.triangles[tree.tri_start[roots[j]] : tree.tri_stop[roots[j]]]
            ref = segment_mesh_distance(p0[j], p1[j], link.vertices, tris)
            assert d[j] == pytest.approx(ref, abs=1e-12)
            assert np.linalg.norm(s_pt[j] - m_pt[j]) == pytest.approx(d[j], abs=1e-12)
            assert tree.tri_start[roots[j]] <= tri[j] < tree.tri_stop[roots[j]]
            one = segment_mesh_distance(p0[j], p1[j], link.vertices, tree.triangles[tri[j]][None])
            assert one == pytest.approx(d[j], abs=1e-12)  # the nearest triangle it names
        # a hint (any triangle, inside the node or not) seeds the search only: the
        # same exact minimum
        hints = rng.integers(-1, tree.triangles.shape[0], k)
        d2, _, _, _ = segments_tree_nearest(*args, hints)
        assert np.allclose(d2, d, rtol=0.0, atol=1e-15)
        d3, _, _, _ = segments_tree_nearest(*args, tri)  # the nearest itself as the hint
        assert np.allclose(d3, d, rtol=0.0, atol=1e-15)
        # the tree's balls hold their triangles
        for node in rng.integers(0, n_nodes, 50):
            pts = link.vertices[tree.triangles[tree.tri_start[node] : tree.tri_stop[node]]]
            gap = np.linalg.norm(pts.reshape(-1, 3) - tree.node_centre[node], axis=1)
            assert gap.max() <= tree.node_radius[node]


def test_two_workers_give_the_serial_verdicts_and_bounds(stabilizer):
    robot, ws, spans, sweep = stabilizer
    opts = dict(clearance=True, tolerance_m=5e-3, max_nodes=1000, time_limit_s=600.0)
    serial = verify_exact(spans, sweep, ExactOptions(**opts))
    both = verify_exact(spans, sweep, ExactOptions(workers=2, **opts))
    assert [p.verdict for p in both.pairs] == [p.verdict for p in serial.pairs]
    for a, b in zip(serial.pairs, both.pairs, strict=True):
        assert (a.cable, a.link) == (b.cable, b.link)
        assert a.lower_m == b.lower_m and a.upper_m == b.upper_m and a.nodes == b.nodes
        assert a.closed == b.closed and a.stop_reason == b.stop_reason
        check_witness(robot, sweep, b)
    # no sampled pose × configuration comes closer than a reported lower bound
    rng = np.random.default_rng(12)
    m = 400
    pos = rng.uniform(ws.position_min, ws.position_max, (m, 3))
    ang = rng.uniform(ws.angle_min, ws.angle_max, (m, 3))
    q = rng.uniform(sweep.lower, sweep.upper, (m, len(sweep.names)))
    tfs = sweep.link_transforms(q)
    names = [lk.name for lk in sweep.device.links]
    for pair in both.pairs[::3]:
        i, ell = robot.names.index(pair.cable), names.index(pair.link)
        ends = scipy_ends("XYZ", robot.base_anchors[i], pos, ang)
        link = sweep.device.links[ell]
        for j in range(0, m, 4):
            verts = link.vertices @ tfs[j, ell, :3, :3].T + tfs[j, ell, :3, 3]
            d = segment_mesh_distance(robot.platform_anchors[i], ends[j], verts, link.triangles)
            assert d >= pair.lower_m


def test_clearance_decides_every_pair_first_and_labels_open_intervals(stabilizer):
    """A total budget far too small to close the intervals: the collision (cable 8 ×
    arm_z) that the plain decision finds is kept, every pair is decided, and the
    pairs whose interval did not close say so."""
    robot, _, spans, sweep = stabilizer
    plain = verify_exact(spans, sweep, ExactOptions())
    tight = verify_exact(
        spans, sweep, ExactOptions(clearance=True, tolerance_m=1e-5, max_total_nodes=240)
    )
    assert tight.counts() == plain.counts() == {"collision": 1, "clear": 23, "undecided": 0}
    assert sum(p.nodes for p in tight.pairs) <= 240 + 24 * 32
    opened = [p for p in tight.pairs if not p.closed]
    assert opened, "a 240-node budget cannot close 24 intervals to 10 µm"
    for p in tight.pairs:
        assert p.closed == (p.upper_m - p.lower_m <= 1e-5)
        assert p.interval_status == ("closed" if p.closed else "open")
        if not p.closed:
            assert p.stop_reason == "nodes"
        # no pair starves: each got a share of the budget
        assert p.nodes >= 1
        check_witness(robot, sweep, p)
        kind = "collision" if p.verdict == "collision" else "closest_found"
        assert p.witness_kind == kind
    for p in plain.pairs:
        assert p.stop_reason == ("span" if p.span_verdict == "clear" else "decided")


def test_per_pair_time_and_bad_options():
    with pytest.raises(InputError, match="workers"):
        ExactOptions(workers=0)
    with pytest.raises(InputError, match="pair_time_limit_s"):
        ExactOptions(pair_time_limit_s=-1.0)
    with pytest.raises(InputError, match="max_total_nodes"):
        ExactOptions(max_total_nodes=0)
