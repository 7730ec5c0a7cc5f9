"""Connected components of an undirected graph given by its edges.

The closed-mesh shells (`cablespan.geometry.kernels.containment`) and the pieces of
exact mode (`cablespan.geometry.exact.pieces`) label their components here. The labels
are scipy.sparse.csgraph.connected_components' (0 for the component of node 0, then in
the order of each component's smallest node), bit for bit (tests/test_components.py);
computing them in numpy spares every process the import of scipy.sparse (0.07–0.09 s
of CPU with scipy.spatial, which needs it).
"""

from __future__ import annotations

import numpy as np


def component_labels(nodes: int, edges: np.ndarray) -> np.ndarray:
    """(nodes,) int64 labels 0 .. C − 1 of the connected components of the graph on
    ``nodes`` nodes with undirected ``edges`` (E, 2) (self-loops and repeats allowed),
    numbered in the order of each component's smallest node.

    Each node holds a parent, at first itself. A round hooks the parent of each edge's
    end with the larger parent onto the smaller parent (so parents only decrease),
    then halves every path to its root until each node points at a root. The rounds
    stop when both ends of every edge have the same root: each component is then one
    tree whose root is its smallest node."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    parent = np.arange(nodes, dtype=np.int64)
    if e.shape[0]:
        a, b = e[:, 0], e[:, 1]
        while True:
            pa, pb = parent[a], parent[b]
            if np.array_equal(pa, pb):
                break
            low = np.minimum(pa, pb)
            np.minimum.at(parent, pa, low)
            np.minimum.at(parent, pb, low)
            while True:
                grand = parent[parent]
                if np.array_equal(grand, parent):
                    break
                parent = grand
    _, labels = np.unique(parent, return_inverse=True)
    return labels.reshape(-1).astype(np.int64)
