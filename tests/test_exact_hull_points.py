"""A piece keeps only its hull's vertices (docs/exact.md §8.17): every per-point bound of
the chain kernels is concave in the point, so its minimum over all the points of a piece
is the minimum over the vertices of their hull. Checked on example-robot-data's UR5
under CoGiRo's platform (tests/support/robot_packages.py): the chain bounds and their
split shares of random sub-boxes, pieces and directions through the hull-vertex tree
equal those through a tree that keeps every vertex, to rounding."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from cablespan.geometry.exact import pieces as pieces_module
from cablespan.geometry.exact.bounds import NodeBounds
from cablespan.geometry.span_mode.search import LinkGeometry
from cablespan.geometry.spans.span_set import compute_spans
from support.joint_boxes import joint_boxes, unit_directions
from support.pair_search import pair_search
from support.robot_packages import arm_scene


@pytest.fixture(scope="module")
def scenes():
    out = {}
    for ranges in ("home30", "full"):
        robot, ws, sweep = arm_scene("ur5", ranges)
        out[ranges] = (compute_spans(robot, ws), sweep)
    return out


@pytest.mark.parametrize(
    "ranges, link",
    [("home30", "wrist_3_link"), ("home30", "forearm_link"), ("full", "wrist_2_link")],
)
def test_hull_vertices_give_every_points_bound(scenes, ranges, link, monkeypatch):
    spans, sweep = scenes[ranges]
    ell = [lk.name for lk in sweep.device.links].index(link)
    s = pair_search(spans, sweep, 6, ell)
    g, hull_bounds = s.geometry, s.bounds
    hull_tree = g.pieces
    monkeypatch.setattr(pieces_module, "_HULL_ABOVE_POINTS", 10**9)
    every = pieces_module.piece_tree(LinkGeometry(sweep.device.links[ell]))
    g_every = copy.copy(g)
    g_every.pieces = every
    every_bounds = NodeBounds(g_every)
    # the same tree, fewer points: the root's hull holds far fewer than its vertices
    assert np.array_equal(hull_tree.children, every.children)
    size = lambda t: t.pt_stop - t.pt_start  # noqa: E731
    assert np.all(size(hull_tree) <= size(every)) and size(hull_tree)[0] < size(every)[0]
    assert np.all(hull_tree.slack < 1e-12)

    rng = np.random.default_rng(11 + ell)
    lo0, hi0 = g.lo0[6:], g.hi0[6:]
    k = 48
    frac = rng.choice([1.0, 0.3, 0.05, 0.01], (k, 1))
    _, _, q_c, h = joint_boxes(rng, lo0, hi0, frac)
    n = unit_directions(rng, k)
    tfs = g.place(q_c)
    lrot, lt = tfs[:, :3, :3], tfs[:, :3, 3]
    joints = g.joint_frames(q_c)
    frames = g.path_frames(q_c)
    # the root and pieces of every size, the largest (hulled) ones among them
    big = np.flatnonzero(size(every) > 24)
    piece = np.concatenate(
        [np.zeros(8, np.int64), rng.choice(big, k - 16), rng.integers(0, big.max() + 1, 8)]
    )
    for sw in (True, False):
        got = []
        for nb in (hull_bounds, every_bounds):
            swept = nb.swept_ball(piece, lrot, lt, h, frames) if sw else None
            got.append(nb.chain_bounds(piece, lrot, lt, n, h, joints, swept))
        (b_hull, l_hull), (b_every, l_every) = got
        scale = 1e-12 * (1.0 + np.abs(b_every))
        assert np.all(np.abs(b_hull - b_every) <= scale), np.max(np.abs(b_hull - b_every))
        assert np.allclose(l_hull, l_every, rtol=1e-9, atol=1e-12)
