"""Which spans contain which points: the paper's dot-product test, for many points at once.

Point x lies in span i when n_f·x − P_f <= tol for every face f of P_i (the
halfspace form of `SpanPolyhedron`: ``normals @ x <= offsets``, docs/math.md §3). The
tolerance errs towards "inside" (`Tolerances.membership_m`): vertices and points
on a face count as inside, and the rounding of a dot product cannot push a
point of P out of it.

Two implementations of the same contract:

* `points_in_spans`: a compiled kernel (numba, float64, one thread). It takes
  the points in blocks of 256; for each span it first tests the block against
  a bounding box of the span, skips the span when no point of the block passes,
  then tests the remaining halfspaces four at a time and stops as soon as no
  point of the block is left inside. Within a block the loops are branch-free
  (a running max of the excess n·x − P), which the compiler turns into SIMD
  code: on scattered points a branch per point and face mispredicts, and the
  per-point early-exit version measured about half as fast.
* `points_in_spans_numpy`: plain vectorised numpy, the reference and baseline:
  every face of every span stacked, one matrix product, a segmented max.

The bounding box never changes an answer. Each of its six sides s·x_m <= c
(s = ±1) is either

* a face of P with normal exactly s·e_m (the hidden and coplanar box faces).
  The kernel tests it as ``s·x_m − P_f > tol``, which is bit for bit the dot
  product n_f·x − P_f (the other two products are exact zeros), so that face
  is dropped from the halfspace list; or
* a bound by weak LP duality on the set the test accepts, P_tol = {x : N x <=
  o + tol}: for λ >= 0 with Σ_f λ_f n_f = s·e_m, every x in P_tol has
  s·x_m <= Σ_f λ_f (o_f + tol). λ is taken among the basic solutions (three
  faces at a time; they contain the LP optimum), and the bound is rounded
  outward for the residual of the 3×3 solve and for the rounding of the
  kernel's dot products. A side with no such λ is not bounded.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.compiled import kernel
from cablespan.geometry.errors import InputError
from cablespan.geometry.spans.polyhedron import SpanPolyhedron
from cablespan.geometry.tolerances import DEFAULT, EPS

# Rows of points per block in the numpy reference: bounds its (rows, faces) scratch.
_NUMPY_BLOCK_ROWS = 65_536
# Points per block in the kernel (its four scratch rows stay in the L1 cache).
_BLOCK_ROWS = 256
# Faces tested between two early-exit checks in the kernel.
_FACE_BLOCK = 4
# Triples of faces whose normals are this close to coplanar are not used for a bound.
_MIN_TRIPLE_DET = 1e-9


def points_in_spans(
    points: np.ndarray,
    polyhedra: Sequence[SpanPolyhedron],
    tol: float = DEFAULT.membership_m,
) -> np.ndarray:
    """Membership of every point in every span (compiled kernel, one thread).

    points : (N, 3) float, metres, platform frame
    polyhedra : n spans
    tol : metres, >= 0; a point is inside when n·x − P <= tol on every face
    returns : (N, n) bool, True where point k lies in span i
    """
    pts = _check_points(points)
    tol = _check_tol(tol)
    table = pack_spans(polyhedra, tol)
    out = np.zeros((pts.shape[0], table.n_spans), dtype=np.bool_)
    if out.size:
        _membership_kernel(
            pts,
            table.box,
            table.normals,
            table.offsets,
            table.starts,
            tol,
            _BLOCK_ROWS,
            _FACE_BLOCK,
            out,
        )
    return out


def points_in_spans_numpy(
    points: np.ndarray,
    polyhedra: Sequence[SpanPolyhedron],
    tol: float = DEFAULT.membership_m,
) -> np.ndarray:
    """The same answer as `points_in_spans`, in plain numpy (the reference).

    points : (N, 3) float, metres, platform frame
    returns : (N, n) bool
    """
    pts = _check_points(points)
    tol = _check_tol(tol)
    normals, offsets, starts = _stack(_check_polyhedra(polyhedra))
    n = len(starts) - 1
    out = np.zeros((pts.shape[0], n), dtype=np.bool_)
    if not out.size:
        return out
    for begin in range(0, pts.shape[0], _NUMPY_BLOCK_ROWS):
        block = pts[begin : begin + _NUMPY_BLOCK_ROWS]
        excess = block @ normals.T - offsets  # (rows, total faces)
        worst = np.maximum.reduceat(excess, starts[:-1], axis=1)  # (rows, n)
        out[begin : begin + block.shape[0]] = worst <= tol
    return out


@dataclass(frozen=True)
class SpanTable:
    """Spans packed for the kernel.

    box : (n, 6) float; side 2m + (s > 0) rejects x when s·x_m − box > tol
    normals : (F, 3), offsets : (F,): the faces not already tested by the box
    starts : (n + 1,) int64; span i's faces are starts[i]:starts[i + 1]
    """

    box: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    starts: np.ndarray

    @property
    def n_spans(self) -> int:
        return self.box.shape[0]


def _check_points(points: np.ndarray) -> np.ndarray:
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("points", "expected an (N, 3) array of numbers") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError("points", f"has shape {pts.shape}; expected (N, 3)")
    bad = ~np.isfinite(pts)
    if bad.any():
        k, m = np.argwhere(bad)[0]
        raise InputError(f"points[{k}][{m}]", f"= {pts[k, m]!r} is not finite")
    return np.ascontiguousarray(pts)


def _check_tol(tol: float) -> float:
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating, np.integer)):
        raise InputError("tol", f"expected a number of metres, got {tol!r}")
    value = float(tol)
    if not np.isfinite(value) or value < 0:
        raise InputError("tol", f"= {tol!r}; expected a finite number of metres >= 0")
    return value


def _check_polyhedra(polyhedra: Sequence[SpanPolyhedron]) -> list[tuple[np.ndarray, ...]]:
    """(normals, offsets, vertices) of each polyhedron, validated."""
    if isinstance(polyhedra, SpanPolyhedron) or not isinstance(polyhedra, Sequence):
        raise InputError("polyhedra", "expected a sequence of SpanPolyhedron")
    faces = []
    for i, poly in enumerate(polyhedra):
        if not isinstance(poly, SpanPolyhedron):
            raise InputError(
                f"polyhedra[{i}]", f"expected a SpanPolyhedron, got {type(poly).__name__}"
            )
        nrm = np.asarray(poly.normals, dtype=np.float64)
        off = np.asarray(poly.offsets, dtype=np.float64)
        if nrm.ndim != 2 or nrm.shape[1] != 3 or off.shape != (nrm.shape[0],) or not len(off):
            raise InputError(f"polyhedra[{i}]", "expected normals (F, 3) and offsets (F,), F > 0")
        verts = np.asarray(poly.vertices, dtype=np.float64)
        if not (np.all(np.isfinite(nrm)) and np.all(np.isfinite(off))):
            raise InputError(f"polyhedra[{i}]", "normals and offsets must be finite")
        if verts.ndim != 2 or verts.shape[1] != 3 or not len(verts):
            raise InputError(f"polyhedra[{i}]", "expected vertices (V, 3), V > 0")
        faces.append((nrm, off, verts))
    return faces


def _stack(faces: list[tuple[np.ndarray, ...]]):
    starts = np.zeros(len(faces) + 1, dtype=np.int64)
    starts[1:] = np.cumsum([len(face[1]) for face in faces])
    if not faces:
        return np.zeros((0, 3)), np.zeros(0), starts
    normals = np.ascontiguousarray(np.concatenate([face[0] for face in faces]))
    offsets = np.ascontiguousarray(np.concatenate([face[1] for face in faces]))
    return normals, offsets, starts


def pack_spans(polyhedra: Sequence[SpanPolyhedron], tol: float) -> SpanTable:
    """The spans as the membership kernel reads them (`SpanTable`): each span's
    axis-aligned box holding its polyhedron grown by ``tol`` (a face on an axis is the
    box's side; any other side is bounded from above by `_dual_bound`), and the faces
    that the box does not already test."""
    faces = _check_polyhedra(polyhedra)
    box = np.full((len(faces), 6), np.inf)
    rest = []
    for i, (nrm, off, verts) in enumerate(faces):
        # |x|_∞ of any accepted point, with room: P_tol is P grown by about tol.
        scale = 1.0 + 2.0 * float(np.abs(verts).max()) + 1e6 * tol
        keep = np.ones(len(off), dtype=bool)
        for side in range(6):
            m, sign = side // 2, (1.0 if side % 2 else -1.0)
            axis = np.zeros(3)
            axis[m] = sign
            exact = np.flatnonzero(np.all(nrm == axis, axis=1) & keep)
            if len(exact):
                box[i, side] = off[exact[0]]
                keep[exact[0]] = False
            else:
                box[i, side] = _dual_bound(nrm, off, axis, tol, scale)
        rest.append((nrm[keep], off[keep]))
    normals, offsets, starts = _stack(rest)
    return SpanTable(box=box, normals=normals, offsets=offsets, starts=starts)


def _dual_bound(
    normals: np.ndarray, offsets: np.ndarray, direction: np.ndarray, tol: float, scale: float
) -> float:
    """An upper bound on direction·x over every x the halfspace test accepts, or +inf.

    normals : (F, 3) unit, offsets : (F,), direction : (3,) = ±e_m
    scale : a bound on |x|_∞ of the accepted points, for the rounding allowances
    """
    n_faces = normals.shape[0]
    if n_faces < 3:
        return np.inf
    triples = np.array(list(itertools.combinations(range(n_faces), 3)), dtype=np.int64)
    mats = normals[triples]  # (T, 3 faces, 3 coords)
    ok = np.abs(np.linalg.det(mats)) > _MIN_TRIPLE_DET
    triples, mats = triples[ok], mats[ok]
    if not len(triples):
        return np.inf
    # λ with Σ_f λ_f n_f = direction: matsᵀ λ = direction.
    rhs = np.broadcast_to(direction, (len(mats), 3))[:, :, None]
    lam = np.linalg.solve(np.swapaxes(mats, 1, 2), rhs)[:, :, 0]
    feasible = np.all(lam >= 0.0, axis=1)
    if not feasible.any():
        return np.inf
    lam, mats, triples = lam[feasible], mats[feasible], triples[feasible]
    # The computed n·x − o of an accepted x is within slack of the exact value,
    # so x lies in P_{tol + slack}.
    slack = 8.0 * EPS * scale
    resid = np.abs(np.einsum("tfc,tf->tc", mats, lam) - direction).sum(axis=1)
    terms = lam * (offsets[triples] + (tol + slack))
    # direction·x = λ·(N x) − r·x <= λ·(o + tol + slack) + |r|₁ |x|_∞, rounded up.
    bounds = terms.sum(axis=1) + (resid + 16.0 * EPS) * scale
    bounds = bounds + 8.0 * EPS * (np.abs(terms).sum(axis=1) + np.abs(bounds))
    return float(bounds.min())


@kernel
def _membership_kernel(points, box, normals, offsets, starts, tol, block_rows, face_block, out):
    """out[k, i] = point k passes span i's six box sides and its faces starts[i]:starts[i+1].

    Points go in blocks of `block_rows`. For each span, the largest excess
    (s·x_m − box, n·x − P) of every point of the block is accumulated over the box
    sides, then over the faces `face_block` at a time; the span is left as soon
    as no point of the block is still inside. The loops over a block have no
    branches, so they compile to SIMD code.
    """
    n_points = points.shape[0]
    n_spans = box.shape[0]
    xs = np.empty(block_rows)
    ys = np.empty(block_rows)
    zs = np.empty(block_rows)
    worst = np.empty(block_rows)
    for begin in range(0, n_points, block_rows):
        rows = min(block_rows, n_points - begin)
        for k in range(rows):
            xs[k] = points[begin + k, 0]
            ys[k] = points[begin + k, 1]
            zs[k] = points[begin + k, 2]
        for i in range(n_spans):
            b0, b1, b2, b3, b4, b5 = (
                box[i, 0],
                box[i, 1],
                box[i, 2],
                box[i, 3],
                box[i, 4],
                box[i, 5],
            )
            alive = 0
            for k in range(rows):
                x, y, z = xs[k], ys[k], zs[k]
                excess = max(max(max(-x - b0, x - b1), max(-y - b2, y - b3)), max(-z - b4, z - b5))
                worst[k] = excess
                alive += excess <= tol
            if alive == 0:
                continue  # out stays False for the whole block
            f = starts[i]
            end = starts[i + 1]
            while f < end and alive > 0:
                stop = min(f + face_block, end)
                for g in range(f, stop):
                    nx, ny, nz, off = normals[g, 0], normals[g, 1], normals[g, 2], offsets[g]
                    for k in range(rows):
                        worst[k] = max(worst[k], nx * xs[k] + ny * ys[k] + nz * zs[k] - off)
                f = stop
                if f < end:
                    alive = 0
                    for k in range(rows):
                        alive += worst[k] <= tol
            if alive > 0:
                for k in range(rows):
                    out[begin + k, i] = worst[k] <= tol
