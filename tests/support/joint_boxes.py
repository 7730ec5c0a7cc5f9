"""Random sub-boxes of a pair's joint box and random directions, for the tests that
check a chain bound against sampling (test_exact_chains, test_exact_bounds_reach,
test_exact_last_arc, test_exact_swept_ball, test_exact_third_order,
test_exact_chain_kernels, test_exact_hull_points)."""

from __future__ import annotations

import numpy as np


def joint_boxes(rng, lo0: np.ndarray, hi0: np.ndarray, frac: np.ndarray, whole_first=False):
    """Sub-boxes of [lo0, hi0] (J,), one per row of ``frac`` (k, 1): each its share of
    every range, about a centre drawn uniformly, clipped to the box; with
    ``whole_first`` the first is the whole box. Returns lo, hi, q_c, h (each (k, J)):
    the corners, the centres and the half-widths."""
    centre = rng.uniform(lo0, hi0, (frac.shape[0], lo0.shape[0]))
    half = 0.5 * frac * (hi0 - lo0)
    lo, hi = np.maximum(centre - half, lo0), np.minimum(centre + half, hi0)
    if whole_first:
        lo[0], hi[0] = lo0, hi0
    return lo, hi, 0.5 * (lo + hi), 0.5 * (hi - lo)


def unit_directions(rng, k: int) -> np.ndarray:
    """(k, 3) unit directions, normal draws normalised."""
    n = rng.normal(size=(k, 3))
    return n / np.linalg.norm(n, axis=1)[:, None]
