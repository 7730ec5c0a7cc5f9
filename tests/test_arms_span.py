"""Span mode on a real arm's chain: example-robot-data's UR5 under CoGiRo's platform
(tests/support/robot_packages.py) with its full URDF ranges, where the distal reach bound
(docs/exact.md §8) is the one that counts over most sub-boxes. Every pair's lower bound
against the brute-force polyhedron–mesh distance (tests/support/oracle.py) at sampled
configurations and the box's corners, the links placed by the numpy kinematics, and the
upper bound re-measured at its witness."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.span_mode.search import VerifyOptions, verify
from cablespan.geometry.spans.span_set import compute_spans
from support.oracle import polyhedron_mesh_distance
from support.robot_packages import arm_scene

LINKS = ("wrist_2_link", "wrist_3_link", "ee_link")


@pytest.mark.slow
def test_span_mode_bounds_hold_on_the_ur5_over_full_ranges():
    robot, ws, sweep = arm_scene("ur5", "full")
    spans = compute_spans(robot, ws)
    cables = (1, 2)  # spans beside the arm's reach (clear) and through it
    polys = [spans.polyhedra[i] for i in cables]
    names = tuple(robot.names[i] for i in cables)
    res = verify(polys, names, robot.radii[list(cables)], sweep, VerifyOptions(max_nodes=400))
    rng = np.random.default_rng(3)
    lo, hi = sweep.lower, sweep.upper
    qs = rng.uniform(lo, hi, (24, lo.shape[0]))
    qs[:6] = np.where(rng.integers(0, 2, (6, lo.shape[0])).astype(bool), hi, lo)
    tfs = sweep.link_transforms(qs)
    link_names = [lk.name for lk in sweep.device.links]
    seen = 0
    for pair in res.pairs:
        if pair.link not in LINKS:
            continue
        seen += 1
        poly = polys[names.index(pair.cable)]
        tris = poly.triangles()
        ell = link_names.index(pair.link)
        link = sweep.device.links[ell]

        def dist(tf, poly=poly, tris=tris, link=link):
            v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
            return polyhedron_mesh_distance(
                poly.vertices, tris, poly.normals, poly.offsets, v, link.triangles
            )

        for k in range(qs.shape[0]):
            assert dist(tfs[k, ell]) >= pair.lower_m - 1e-9
        tw = sweep.link_transforms(pair.witness[None, :])[0, ell]
        assert dist(tw) == pytest.approx(pair.upper_m, abs=1e-7)
    assert seen == len(LINKS) * len(cables)
