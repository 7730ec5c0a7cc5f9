"""Span mode bounds a non-convex link by its hull first (docs/math.md §9), and exact
mode's pre-pass (`verify_spans(prepass=True)`) leaves what the hull does not settle to
the exact search. The hull's bounds are checked against tests/support/oracle.py's brute-force
polyhedron–mesh distance and scipy's ConvexHull; the pre-pass against span mode and
exact mode on a span through the gap of a U."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.optimize import minimize
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation
from support.oracle import point_triangle_distance, polyhedron_mesh_distance
from support.thin_wedge import device, true_distance, u_bracket

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import cablespan.geometry.span_mode.search as verify_module
from cablespan.geometry.exact.search import ExactOptions, verify_exact
from cablespan.geometry.model.device import Device, Joint, make_link
from cablespan.geometry.model.motion import SweepMotion as SweepGeometry
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.span_mode.search import (
    LinkGeometry,
    PairOracle,
    SpanGeometry,
    VerifyOptions,
    verify_spans,
)
from cablespan.geometry.spans.polyhedron import span_polyhedron
from cablespan.geometry.spans.span_set import compute_spans
from exact_scenes import chain_scene


@pytest.fixture(scope="module")
def spans(thin_wedge):
    return thin_wedge


def l_bracket():
    """A non-convex closed L (two boxes united): its hull has a face (the L's
    diagonal) that no triangle covers."""
    long = trimesh.creation.box(extents=(0.6, 0.1, 0.1))
    long.apply_translation([0.3, 0.05, 0.05])
    short = trimesh.creation.box(extents=(0.1, 0.4, 0.1))
    short.apply_translation([0.05, 0.2, 0.05])
    mesh = long.union(short)
    link = make_link("l", mesh.vertices, mesh.faces)
    assert not link.convex and link.hull_vertices.shape[0] < link.vertices.shape[0]
    return link


@pytest.mark.slow
def test_hull_bounds_bracket_the_distance_at_random_placements():
    """With no mesh budget (`mesh_budget=0`, the pre-pass's bounds once spent) the
    oracle answers from the link's hull alone: its lower bound is never above the
    distance to the hull (scipy's ConvexHull) nor to the mesh (tests/support/oracle.py), its
    upper bound is attained by a point of the span and a point of the mesh, and
    where the L's own faces are nearest the interval closes."""
    link = l_bracket()
    geom = LinkGeometry(link)
    rng = np.random.default_rng(5)
    closed = placements = 0
    for trial in range(80):
        lo = rng.uniform(-1.0, 0.0, 3)
        poly = span_polyhedron(lo, lo + rng.uniform(0.2, 1.0, 3), rng.uniform(-2.0, 2.0, 3))
        span = SpanGeometry(poly)
        oracle = PairOracle(span, geom, 1e-4, mesh_budget=0, margin=np.inf)
        tf = np.eye(4)
        tf[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        tf[:3, 3] = poly.vertices.mean(axis=0) + rng.normal(0.0, 0.9, 3)
        lower, upper, p_span, p_link, _ = oracle.evaluate(tf)
        v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
        mesh_d = polyhedron_mesh_distance(
            poly.vertices, poly.triangles(), poly.normals, poly.offsets, v, link.triangles
        )
        hull = ConvexHull(v)
        hull_d = polyhedron_mesh_distance(
            poly.vertices, poly.triangles(), poly.normals, poly.offsets, v, hull.simplices
        )
        if np.any(np.all(poly.vertices @ hull.equations[:, :3].T + hull.equations[:, 3] <= 0, 1)):
            hull_d = 0.0  # a span vertex inside the hull's solid
        assert 0.0 <= lower <= hull_d + 1e-12, trial
        assert lower <= mesh_d + 1e-12 and upper >= mesh_d - 1e-12, trial
        assert np.all(poly.normals @ p_span - poly.offsets <= 1e-12), trial
        a, b, c = (v[link.triangles[:, k]] for k in range(3))
        assert point_triangle_distance(p_link[None], a, b, c).min() <= 1e-9, trial
        assert np.linalg.norm(p_span - p_link) == pytest.approx(upper, abs=1e-12), trial
        settled = upper - lower <= 1e-4 / 2
        assert oracle.stuck == (not settled), trial  # left to the mesh where not settled
        if mesh_d > 0:
            placements += 1
            closed += settled
    assert placements >= 60 and closed >= placements // 2, (closed, placements)
    assert "obj" not in vars(geom)  # the FCL BVH of the mesh was never built


@pytest.mark.parametrize("prepass", [False, True])
def test_a_span_through_the_gap_of_a_u_needs_the_mesh(spans, prepass, monkeypatch):
    """The span crosses the slot of a U: the hull holds part of it, so only the mesh
    (docs/math.md §8) proves the pair clear. Span mode and the pre-pass within its
    mesh budget do; with the budget spent (a link too big for it) the pre-pass
    leaves the pair undecided with a lower bound of 0, and exact mode, which runs
    the pre-pass, still proves it clear."""
    dev = device(u_bracket())
    sweep = JointSweep(dev)
    true = true_distance(spans, dev, np.zeros(0))
    assert true > 0.1
    full = verify_spans(spans, sweep, VerifyOptions(), prepass=prepass).pairs[0]
    assert full.verdict == "clear" and full.lower_m <= true <= full.upper_m + 1e-12
    assert full.upper_m - full.lower_m <= 1e-3
    monkeypatch.setattr(verify_module, "PREPASS_MESH_TRIANGLES", 0)
    cut = verify_spans(spans, sweep, VerifyOptions(), prepass=prepass).pairs[0]
    if not prepass:  # span mode itself has no budget
        assert (cut.verdict, cut.lower_m, cut.upper_m) == (full.verdict, full.lower_m, full.upper_m)
        return
    assert cut.verdict == "undecided" and cut.lower_m == 0.0 and cut.nodes == 1
    pair = verify_exact(spans, sweep, ExactOptions()).pairs[0]
    assert pair.span_verdict == "undecided" and pair.verdict == "clear"
    assert pair.nodes > 0 and 0.0 < pair.lower_m <= pair.upper_m
    assert pair.upper_m >= true - 1e-12  # the cable lies in the span


def test_prepass_keeps_span_modes_verdicts_with_sound_wider_intervals():
    """CoGiRo with the L turning ±1.5 rad under its platform: the pre-pass decides every
    pair span mode decides, with the same verdict; each of its bounds is valid against
    span mode's (a lower bound never above the other's attained upper bound), and a
    decided interval stays wider than the tolerance only after
    `PREPASS_CLOSING_NODES` nodes."""
    root = Path(__file__).resolve().parents[1]
    data = json.loads((root / "geometry" / "data" / "cogiro.json").read_text())
    cogiro = compute_spans(robot_from_dict(data), workspace_from_dict(data["default_workspace"]))
    down = np.eye(4)
    down[:3, 3] = (0.0, 0.0, -0.4)
    yaw = Joint("yaw", "revolute", None, "l", down, np.array([0.0, 0.0, 1.0]), -1.5, 1.5)
    sweep = JointSweep(Device("l-under", (l_bracket(),), (yaw,)))
    span = verify_spans(cogiro, sweep, VerifyOptions())
    pre = verify_spans(cogiro, sweep, VerifyOptions(), prepass=True)
    assert {p.verdict for p in span.pairs} == {"clear", "contact"}
    for a, b in zip(span.pairs, pre.pairs, strict=True):
        assert a.verdict == b.verdict
        assert b.lower_m <= a.upper_m and a.lower_m <= b.upper_m
        if b.upper_m - b.lower_m > 1e-3:
            assert b.nodes >= verify_module.PREPASS_CLOSING_NODES


@pytest.mark.slow
@pytest.mark.parametrize(("seed", "kinds"), [(1, "RPR"), (2, "RRR")])
def test_span_mode_on_a_joint_chain_never_beats_sampling_with_local_optimisation(seed, kinds):
    """Span mode bounds a sub-box of a joint chain by the second-order bound of
    docs/exact.md §7 as well: on held-out chain scenes (benchmarks/exact_scenes.py), no
    configuration found by dense sampling and L-BFGS-B polishing comes nearer the span
    than a pair's lower bound (tests/support/oracle.py's brute-force polyhedron–mesh distance),
    and the upper bound is the distance at the witness."""
    robot, ws, sweep = chain_scene(seed, kinds)
    chain_spans = compute_spans(robot, ws)
    motion = SweepGeometry(sweep)
    res = verify_spans(chain_spans, sweep, VerifyOptions(tolerance_m=1e-3))
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
    chains = 0
    for pair in res.pairs:
        assert pair.verdict != "undecided" and pair.upper_m - pair.lower_m <= 1e-3
    # The two nearest pairs that are not in contact, against the oracle (18 ms a call).
    near = sorted((p for p in res.pairs if p.lower_m > 0), key=lambda p: p.lower_m)[:2]
    for pair in near:
        i, ell = robot.names.index(pair.cable), sweep.device.link_index[pair.link]
        poly, link = chain_spans.polyhedra[i], sweep.device.links[ell]
        dims = np.flatnonzero((motion.coeffs[ell] > 0) & (hi > lo))
        chains += motion.chain(ell, dims) is not None and dims.shape[0] >= 2

        def distance(q, poly=poly, link=link, ell=ell):
            tf = sweep.link_transforms(np.clip(q, lo, hi)[None])[0, ell]
            v = link.vertices @ tf[:3, :3].T + tf[:3, 3]
            return polyhedron_mesh_distance(
                poly.vertices, poly.triangles(), poly.normals, poly.offsets, v, link.triangles
            )

        qs = rng.uniform(lo, hi, (60, lo.shape[0]))
        qs[:20] = np.where(rng.integers(0, 2, (20, lo.shape[0])).astype(bool), hi, lo)
        values = np.array([distance(q) for q in qs])
        assert values.min() >= pair.lower_m, pair
        bounds = list(zip(lo, hi, strict=True))
        polished = minimize(
            distance,
            qs[np.argmin(values)],
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": 20},
        )
        assert polished.fun >= pair.lower_m, pair
        assert distance(pair.witness) == pytest.approx(pair.upper_m, abs=1e-9)
    assert chains >= 1 and len(near) == 2  # the chain bound was in use
