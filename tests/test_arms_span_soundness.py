"""Soundness of span mode's chain search on a real 6-joint arm at reduced ranges:
example-robot-data's UR5 under CoGiRo's platform (tests/support/robot_packages.py), every
joint within ±30° of a home configuration, the span of cable 6 (it passes 5–8 cm from
the forearm and the first wrist link, the closest clear pairs) and of cable 3.

For the closest clear pairs, dense sampling of the joint box (uniform, the box's
corners, and around the reported witness) followed by a local optimisation (Powell,
within the box) from the nearest samples, of the brute-force polyhedron–mesh distance
(tests/support/oracle.py: the link placed by the numpy kinematics, no FCL, no kernel
of the library), never finds a distance below the reported lower bound; and the upper
bound is the distance re-measured at the witness. The budget counts nodes, so the
result is the same on any machine."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.span_mode.search import VerifyOptions, verify
from cablespan.geometry.spans.span_set import compute_spans
from scipy.optimize import minimize
from support.oracle import polyhedron_mesh_distance_pruned
from support.robot_packages import arm_scene

CABLES = (2, 5)  # CoGiRo's cables 3 and 6
PAIRS = (("6", "wrist_1_link"), ("6", "forearm_link"), ("3", "upper_arm_link"))


@pytest.mark.slow
def test_no_sample_or_local_minimum_beats_span_modes_lower_bound_on_the_ur5():
    robot, ws, sweep = arm_scene("ur5", "home30")
    spans = compute_spans(robot, ws)
    polys = [spans.polyhedra[i] for i in CABLES]
    names = tuple(robot.names[i] for i in CABLES)
    res = verify(polys, names, robot.radii[list(CABLES)], sweep, VerifyOptions())
    link_names = [lk.name for lk in sweep.device.links]
    lo, hi = sweep.lower, sweep.upper
    rng = np.random.default_rng(11)
    checked = 0
    for pair in res.pairs:
        if (pair.cable, pair.link) not in PAIRS:
            continue
        assert pair.verdict == "clear" and pair.stop_reason == "decided"
        assert pair.upper_m - pair.lower_m <= 1e-3 + 1e-12  # closed to the tolerance
        poly = polys[names.index(pair.cable)]
        tris = poly.triangles()
        ell = link_names.index(pair.link)
        link = sweep.device.links[ell]

        def dist(q, poly=poly, tris=tris, link=link, ell=ell):
            tf = sweep.link_transforms(np.clip(q, lo, hi)[None])[0, ell]
            v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
            return polyhedron_mesh_distance_pruned(
                poly.vertices, tris, poly.normals, poly.offsets, v, link.triangles
            )

        assert dist(pair.witness) == pytest.approx(pair.upper_m, abs=1e-7)
        qs = rng.uniform(lo, hi, (24, lo.shape[0]))
        qs[:8] = np.where(rng.integers(0, 2, (8, lo.shape[0])).astype(bool), hi, lo)
        near = pair.witness + rng.uniform(-0.05, 0.05, (8, lo.shape[0]))
        samples = np.clip(np.concatenate([qs, near]), lo, hi)
        values = np.array([dist(q) for q in samples])
        assert values.min() >= pair.lower_m - 1e-9
        for start in samples[np.argsort(values)[:2]]:
            found = minimize(
                dist, start, method="Powell", bounds=list(zip(lo, hi, strict=True)),
                options={"maxfev": 50, "xtol": 1e-3},
            )  # fmt: skip
            assert found.fun >= pair.lower_m - 1e-9
        checked += 1
    assert checked == len(PAIRS)
