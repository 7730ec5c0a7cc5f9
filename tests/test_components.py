"""`component_labels` (geometry/components.py) against
scipy.sparse.csgraph.connected_components: the same labels, bit for bit, on random
graphs (isolated nodes, self-loops, repeated edges, long paths) and on the example
arms' meshes."""

from __future__ import annotations

import numpy as np
import pytest
from cablespan.geometry.components import component_labels
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from support.robot_packages import arm_scene


def _scipy(nodes: int, edges: np.ndarray) -> np.ndarray:
    graph = coo_matrix((np.ones(edges.shape[0]), (edges[:, 0], edges[:, 1])), (nodes, nodes))
    return connected_components(graph, directed=False)[1].astype(np.int64)


@pytest.mark.parametrize("seed", range(12))
def test_random_graphs(seed):
    rng = np.random.default_rng(seed)
    nodes = int(rng.integers(1, 3000))
    edges = rng.integers(0, nodes, (int(rng.integers(0, 2 * nodes)), 2))
    if seed % 3 == 0:  # a long path in a shuffled order, the worst case for hooking
        order = rng.permutation(nodes)
        edges = np.vstack([edges[:5], np.c_[order[:-1], order[1:]][::-1]])
    labels = component_labels(nodes, edges)
    assert labels.dtype == np.int64
    assert np.array_equal(labels, _scipy(nodes, edges))


def test_no_edges_and_loops():
    assert np.array_equal(component_labels(4, np.zeros((0, 2), dtype=np.int64)), [0, 1, 2, 3])
    assert np.array_equal(component_labels(3, np.array([[2, 2], [1, 0], [0, 1]])), [0, 0, 1])


def test_arm_meshes():
    _, _, sweep = arm_scene("ur5", "full")
    for link in sweep.device.links:
        t = np.asarray(link.triangles, dtype=np.int64)
        edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
        nodes = link.vertices.shape[0]
        assert np.array_equal(component_labels(nodes, edges), _scipy(nodes, edges))
