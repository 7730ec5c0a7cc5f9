"""The span polyhedron P = conv(B ∪ {b}): an axis-aligned box B plus a pyramid with apex b.

Exact face characterisation (the paper's Section 5 and the particular cases it
skips). Box face f = 2·m + side is the face of axis m on the low (side 0, outward
normal −e_m) or high (side 1, +e_m) side. Relative to the apex a face is

* visible: the apex lies strictly beyond its plane;
* coplanar: the apex lies on its plane (exact float comparison, no arithmetic);
* hidden: otherwise.

For a box with positive widths and at least one visible face, P's faces are the
hidden box faces, the coplanar box faces extended by the apex (the triangles that
would lie in their plane merge into one polygon), and one triangle (apex, edge)
for every box edge between a visible and a hidden face. A corner of the box is a
vertex of P exactly when it touches a hidden face. With no visible face the apex
is in the closed box and P is the box. A box flat on one axis with the apex off
its plane is a rectangle-based pyramid. Any other flat case would have zero
volume: its zero-width axes are widened outward by ``Tolerances.degenerate_pad_m``
(by at least one ulp where the pad is below it; P only grows, so soundness holds)
and it is then handled as above.

Every comparison that picks the case is exact; normals are exact axis vectors for
box-plane faces and e_m × (apex − c) for triangles, accurate to rounding. Offsets
are rounded outward (``_OFFSET_ROUNDING_ULPS``): a computed n·x carries an error of
at most 1.5·eps·|x|₁ (a 3-term dot product with |n_i| <= 1), and |x|₁ <= max |v|₁
for x ∈ P, so the largest computed n·v plus 8·eps·max |v|₁ is at or above n·x for
every x ∈ P, computed or exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cablespan.geometry.errors import InputError
from cablespan.geometry.tolerances import DEFAULT, EPS, Tolerances

FACE_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")
CASES = (
    "apex_in_box",
    "one_visible",
    "two_visible",
    "three_visible",
    "flat_pyramid",
)
# Outward rounding of the halfspace offsets, in units of eps · max |v|₁ (module docstring:
# 1.5 for the stored support value, 1.5 for the query's dot product, the rest spare).
_OFFSET_ROUNDING_ULPS = 8.0


@dataclass(frozen=True)
class SpanPolyhedron:
    """A convex polyhedron in vertex, polygon-face and halfspace form.

    apex : (3,) float, metres, platform frame
    box_min, box_max : (3,) float, the box actually used (padded if ``padded``)
    vertices : (V, 3) float
    faces : tuple of vertex-index tuples, counter-clockwise seen from outside
    normals : (F, 3) float, outward unit normals
    points : (F, 3) float, a vertex of each face
    offsets : (F,) float, normals · points rounded outward: the largest normals · v
        over all vertices plus a rounding cover, so that every x ∈ P (its vertices
        included) passes normals @ x <= offsets in floating point
    case : one of CASES
    visible_faces, coplanar_faces : names of box faces ("-x" ... "+z")
    volume : float, cubic metres
    padded : zero-width box axes were widened to avoid a zero-volume polyhedron
    """

    apex: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    vertices: np.ndarray
    faces: tuple[tuple[int, ...], ...]
    normals: np.ndarray
    points: np.ndarray
    offsets: np.ndarray
    case: str
    visible_faces: tuple[str, ...]
    coplanar_faces: tuple[str, ...]
    volume: float
    padded: bool

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """points : (k, 3) → (k,) bool, True where normals·(x − P) <= tol on every face."""
        pts = np.asarray(points, dtype=np.float64)
        return np.all(pts @ self.normals.T - self.offsets <= tol, axis=1)

    def triangles(self) -> np.ndarray:
        """(T, 3) int: a fan triangulation of the faces, same orientation."""
        tris = [(f[0], f[j], f[j + 1]) for f in self.faces for j in range(1, len(f) - 1)]
        return np.array(tris, dtype=np.int64)


def _corner(idx: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([hi[m] if (idx >> m) & 1 else lo[m] for m in range(3)])


def _face_corners(m: int, side: int) -> list[int]:
    """Corner ids of box face (m, side), counter-clockwise seen from outside."""
    u, w = (m + 1) % 3, (m + 2) % 3  # e_u × e_w = e_m
    base = side << m
    loop = [base, base | (1 << u), base | (1 << u) | (1 << w), base | (1 << w)]
    return loop if side == 1 else loop[::-1]


def span_polyhedron(
    box_min: np.ndarray,
    box_max: np.ndarray,
    apex: np.ndarray,
    tolerances: Tolerances = DEFAULT,
) -> SpanPolyhedron:
    """conv(box ∪ {apex}) with its exact face structure.

    box_min, box_max : (3,) float, metres; box_min <= box_max
    apex : (3,) float, metres
    """
    lo = np.array(box_min, dtype=np.float64)
    hi = np.array(box_max, dtype=np.float64)
    a = np.array(apex, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or a.shape != (3,):
        raise InputError("box", "box_min, box_max and apex must have 3 coordinates")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(np.isfinite(a))):
        raise InputError("box", "box and apex must be finite")
    for m in range(3):
        if lo[m] > hi[m]:
            raise InputError(f"box.min[{m}]", f"= {lo[m]:g} is above box.max[{m}] = {hi[m]:g}")
    flat = lo == hi
    if flat.sum() == 1:
        m = int(np.flatnonzero(flat)[0])
        if a[m] != lo[m]:
            return _flat_pyramid(lo, hi, a, m)
    padded = False
    if flat.any():
        pad = tolerances.degenerate_pad_m
        lo = np.where(flat, np.minimum(lo - pad, np.nextafter(lo, -np.inf)), lo)
        hi = np.where(flat, np.maximum(hi + pad, np.nextafter(hi, np.inf)), hi)
        padded = True
    return _solid(lo, hi, a, padded)


def _classify(lo: np.ndarray, hi: np.ndarray, a: np.ndarray) -> list[str]:
    state = []
    for m in range(3):
        for side in (0, 1):
            bound = hi[m] if side else lo[m]
            beyond = a[m] > bound if side else a[m] < bound
            state.append("visible" if beyond else "coplanar" if a[m] == bound else "hidden")
    return state


def _solid(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, padded: bool) -> SpanPolyhedron:
    state = _classify(lo, hi, a)
    visible = [f for f in range(6) if state[f] == "visible"]
    coplanar = [f for f in range(6) if state[f] == "coplanar"]
    corners = np.array([_corner(c, lo, hi) for c in range(8)])
    box_volume = float(np.prod(hi - lo))
    if not visible:
        faces = [_face_corners(f // 2, f % 2) for f in range(6)]
        normals = [_axis_normal(f) for f in range(6)]
        return _assemble(
            a,
            lo,
            hi,
            corners,
            faces,
            normals,
            "apex_in_box",
            [],
            coplanar,
            box_volume,
            padded,
            apex_used=False,
        )

    def faces_of(c: int) -> list[int]:
        return [2 * m + ((c >> m) & 1) for m in range(3)]

    kept = [c for c in range(8) if any(state[f] == "hidden" for f in faces_of(c))]
    apex_id = 8  # provisional index; renumbered in _assemble
    faces: list[list[int]] = []
    normals: list[np.ndarray] = []
    for f in range(6):
        m, side = f // 2, f % 2
        loop = _face_corners(m, side)
        if state[f] == "hidden":
            faces.append(loop)
            normals.append(_axis_normal(f))
        elif state[f] == "coplanar":
            poly: list[int] = []
            for j, c in enumerate(loop):
                nxt, prv = loop[(j + 1) % 4], loop[j - 1]
                out_vis = state[_shared_face(c, nxt, f)] == "visible"
                in_vis = state[_shared_face(prv, c, f)] == "visible"
                if c in kept:
                    poly.append(c)
                if out_vis and not in_vis:
                    poly.append(apex_id)
            faces.append(poly)
            normals.append(_axis_normal(f))
    for f in range(6):
        if state[f] != "hidden":
            continue
        loop = _face_corners(f // 2, f % 2)
        for j, c1 in enumerate(loop):
            c2 = loop[(j + 1) % 4]
            if state[_shared_face(c1, c2, f)] == "visible":
                faces.append([c2, c1, apex_id])
                edge = corners[c1] - corners[c2]
                n = np.cross(edge, a - corners[c2])
                normals.append(_unit(n))
    volume = box_volume
    for f in visible:
        m, side = f // 2, f % 2
        u, w = (m + 1) % 3, (m + 2) % 3
        area = (hi[u] - lo[u]) * (hi[w] - lo[w])
        dist = a[m] - hi[m] if side else lo[m] - a[m]
        volume += area * dist / 3.0
    case = ("one_visible", "two_visible", "three_visible")[len(visible) - 1]
    return _assemble(
        a,
        lo,
        hi,
        corners,
        faces,
        normals,
        case,
        visible,
        coplanar,
        float(volume),
        padded,
        apex_used=True,
        keep=kept,
    )


def _shared_face(c1: int, c2: int, f: int) -> int:
    """The box face other than f that contains the edge c1–c2 (corner ids)."""
    diff = c1 ^ c2
    for m in range(3):
        if m != f // 2 and not (diff >> m) & 1:
            return 2 * m + ((c1 >> m) & 1)
    raise AssertionError("corners do not form an edge of face f")


def _unit(n: np.ndarray) -> np.ndarray:
    """n / |n|, scaled first so that tiny edges (|n|² below the float range) give no NaN."""
    n = n / np.abs(n).max()
    return n / np.linalg.norm(n)


def _axis_normal(f: int) -> np.ndarray:
    n = np.zeros(3)
    n[f // 2] = 1.0 if f % 2 else -1.0
    return n


def _flat_pyramid(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, m: int) -> SpanPolyhedron:
    """Box flat on axis m, apex off its plane: rectangle base plus four triangles."""
    side = 0 if a[m] > lo[m] else 1  # the base faces away from the apex
    base_face = 2 * m + side
    corners = np.array([_corner(c, lo, hi) for c in range(8)])
    loop = _face_corners(m, side)
    faces = [loop]
    normals = [_axis_normal(base_face)]
    for j, c1 in enumerate(loop):
        c2 = loop[(j + 1) % 4]
        faces.append([c2, c1, 8])
        n = np.cross(corners[c1] - corners[c2], a - corners[c2])
        normals.append(_unit(n))
    u, w = (m + 1) % 3, (m + 2) % 3
    volume = (hi[u] - lo[u]) * (hi[w] - lo[w]) * abs(a[m] - lo[m]) / 3.0
    visible = [2 * m + (1 - side)]
    return _assemble(
        a,
        lo,
        hi,
        corners,
        faces,
        normals,
        "flat_pyramid",
        visible,
        [],
        float(volume),
        False,
        apex_used=True,
        keep=loop,
    )


def _assemble(
    apex,
    lo,
    hi,
    corners,
    faces,
    normals,
    case,
    visible,
    coplanar,
    volume,
    padded,
    apex_used,
    keep=None,
) -> SpanPolyhedron:
    keep = sorted(keep) if keep is not None else list(range(8))
    index = {c: i for i, c in enumerate(keep)}
    verts = [corners[c] for c in keep]
    if apex_used:
        index[8] = len(verts)
        verts.append(apex)
    vertices = np.array(verts)
    faces_t = tuple(tuple(index[c] for c in face) for face in faces)
    normals_a = np.array(normals)
    points = vertices[[face[0] for face in faces_t]]
    # Outward rounding (module docstring): support over all vertices plus a cover.
    support = (vertices @ normals_a.T).max(axis=0)
    cover = _OFFSET_ROUNDING_ULPS * EPS * float(np.abs(vertices).sum(axis=1).max())
    return SpanPolyhedron(
        apex=apex,
        box_min=lo,
        box_max=hi,
        vertices=vertices,
        faces=faces_t,
        normals=normals_a,
        points=points,
        offsets=support + cover,
        case=case,
        visible_faces=tuple(FACE_NAMES[f] for f in visible),
        coplanar_faces=tuple(FACE_NAMES[f] for f in coplanar),
        volume=volume,
        padded=padded,
    )
