"""Exact verdicts: does the actual cable ever touch the link, over workspace × joints?

Span mode (geometry.verify) compares a link with the span polyhedron P_i, a large
convex volume around every position of cable i. A link that enters P_i may still
never meet the cable itself. Exact mode decides each (cable i, link ℓ) pair that
span mode did not prove ``clear`` by a best-first branch and bound jointly over
the workspace box (p, θ: six coordinates, zero-width ones never split) and the
link's dependent configuration coordinates (those with a motion bound > 0).

Node W′ × Q′ (a workspace sub-box times a configuration sub-box), centre (x_c, q_c):

* upper (MATH.md §7): the actual cable at the centre pose, the segment from b_i to
  A_i(x_c) = R(θ_c)ᵀ(a_i − p_c), against the link placed at q_c. FCL (a capsule of
  the cable radius against the link) proposes the nearest points; the value kept is
  re-measured exactly without FCL (the distance from the proposed point of the
  cable axis to the link's triangles, or the full segment–triangle distance when
  FCL reports contact), so every upper bound is attained at a real pose and
  configuration.
* lower (MATH.md §1–3, §5–7): a one-shot certified box B(W′) of A_i over W′
  (`geometry.enclosure.subbox_enclosure`, intersected with the whole workspace's
  certified box, both valid) gives P(W′) = conv(B(W′) ∪ {b_i}), which holds the
  cable for every pose in W′. For any unit n, min over link hull vertices of n·y
  minus max over P(W′) of n·w (the apex or the box corner furthest along n) is a
  lower bound on dist(P(W′), link(q_c)) (MATH.md §6, a separating plane; the mesh
  lies in its hull). n is the unit vector between the centre's nearest points,
  the optimal direction as W′ shrinks to a pose. When this plane bound does not
  settle the node, the span oracle of span mode (`span_polyhedron(B(W′), b_i)` →
  `PairOracle.evaluate`) may be asked for a tighter one (``span_oracle``). Then
  subtract δ(Q′) = Σ_j c_ℓj h_j, the sweep's proven motion bound (MATH.md §4–5),
  and a rounding allowance; clamp at the span-mode lower bound (a valid lower bound
  for every node, since P_i holds every cable position) and at 0.

Distances are between the cable's axis (a segment) and the link's mesh; margin =
cable radius + safety margin, as in span mode. Verdicts:

* ``collision`` when upper <= margin: a witness pose and configuration at which
  the cable axis comes within the margin of the link (re-evaluating the cable and
  the link there reproduces the distance);
* ``clear`` when every open node's lower bound is > margin: the true minimum
  clearance over the whole workspace and sweep lies in [lower, upper];
* ``undecided`` when the node or time budget runs out first, with the bounds
  reached.

The search stops as soon as the verdict is decided; ``clearance=True`` keeps
refining until upper − lower <= tolerance. Nodes are expanded smallest lower
bound first, ties broken by insertion order; no randomness, so the result is a
pure function of the inputs (unless the time limit cuts the search).
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from geometry import fcl_adapter
from geometry.distance import closest_points_on_triangles
from geometry.enclosure import subbox_enclosure
from geometry.errors import Cancelled, InputError
from geometry.polyhedron import span_polyhedron
from geometry.spans import SpanSet
from geometry.sweep import Sweep
from geometry.tolerances import EPS
from geometry.verify import (
    LinkGeometry,
    PairOracle,
    SpanGeometry,
    Verification,
    VerifyOptions,
    verify_spans,
)

VERDICTS = ("collision", "clear", "undecided")
# Rounding allowance of a plane bound n·y − n·w, relative to the largest coordinate
# involved: a 3-term dot product is off by at most 1.5·eps·|x|₁ <= 2.6·eps·|x|∞ per
# side, and the transform of a hull vertex adds a few more ulps; 64 covers it widely.
_PLANE_ROUNDING_ULPS = 64.0
# Half-widths of a sub-box are widened by this many ulps of its end values so that
# centre ± half covers [lo, hi] despite the rounding of both.
_HALF_ULPS = 4.0
# FCL distances at or below this (metres) are treated as contact: the exact
# segment–triangle distance then decides.
_FCL_CONTACT_M = 1e-9


@dataclass(frozen=True)
class ExactOptions:
    """tolerance_m : target width of [lower, upper] with ``clearance`` (> 0)
    safety_margin_m : added to each cable's radius to form the margin (>= 0)
    max_nodes : nodes per (cable, link) pair before giving up (undecided)
    time_limit_s : wall-clock budget of the whole call (span mode included)
    clearance : refine every pair until upper − lower <= tolerance_m, span-clear
        pairs included, instead of stopping once the verdict is decided
    span_oracle : when the plane bound of a node does not settle it, ask span
        mode's PairOracle (about 1.5 ms per call) for a tighter lower bound
    progress_every : nodes between two progress reports
    """

    tolerance_m: float = 1e-3
    safety_margin_m: float = 0.0
    max_nodes: int = 50_000
    time_limit_s: float = 60.0
    clearance: bool = False
    span_oracle: bool = True
    progress_every: int = 500

    def __post_init__(self) -> None:
        VerifyOptions(self.tolerance_m, self.safety_margin_m, self.max_nodes, self.time_limit_s)
        if not isinstance(self.clearance, bool):
            raise InputError("clearance", f"= {self.clearance!r}; expected true or false")
        if not isinstance(self.span_oracle, bool):
            raise InputError("span_oracle", f"= {self.span_oracle!r}; expected true or false")
        pe = self.progress_every
        if isinstance(pe, bool) or not isinstance(pe, int) or pe < 1:
            raise InputError("progress_every", f"= {pe!r}; expected an integer >= 1")

    def span_options(self) -> VerifyOptions:
        return VerifyOptions(
            tolerance_m=self.tolerance_m,
            safety_margin_m=self.safety_margin_m,
            max_nodes=self.max_nodes,
            time_limit_s=self.time_limit_s,
        )


@dataclass(frozen=True, eq=False)
class Witness:
    """The pose and configuration attaining a pair's upper bound.

    position_m : (3,) platform position p, base frame; angles_rad : (3,) Euler angles
    config : (J,) configuration coordinates (the sweep's ``names`` order)
    distance_m : exact distance between the cable axis b_i → A_i(x) and the link
    cable_platform, link_platform : (3,) the nearest points, platform frame
    cable_base, link_base : (3,) the same points in the base frame (p + R·x)
    """

    position_m: np.ndarray
    angles_rad: np.ndarray
    config: np.ndarray
    distance_m: float
    cable_platform: np.ndarray
    link_platform: np.ndarray
    cable_base: np.ndarray
    link_base: np.ndarray

    @property
    def angles_deg(self) -> np.ndarray:
        return np.rad2deg(self.angles_rad)


@dataclass(frozen=True, eq=False)
class ExactPairResult:
    """Exact verdict of one (cable, link) pair over workspace × sweep.

    lower_m, upper_m : the true minimum distance between cable axis and link lies in
        [lower, upper]; upper is attained at ``witness``
    span_verdict, span_lower_m : span mode's verdict and lower bound for the pair
    nodes : branch-and-bound nodes evaluated (0 when span mode decided)
    """

    cable: str
    link: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: Witness
    span_verdict: str
    span_lower_m: float
    nodes: int
    elapsed_s: float


@dataclass(frozen=True, eq=False)
class ExactVerification:
    pairs: tuple[ExactPairResult, ...]
    config_names: tuple[str, ...]
    elapsed_s: float
    nodes: int
    span: Verification
    options: ExactOptions

    def counts(self) -> dict[str, int]:
        return {v: sum(p.verdict == v for p in self.pairs) for v in VERDICTS}

    def worst(self) -> ExactPairResult:
        """The pair with the smallest clearance above its margin (lower − margin)."""
        return min(self.pairs, key=lambda p: (p.lower_m - p.margin_m, p.upper_m))


@dataclass(frozen=True)
class ExactProgress:
    """A progress report: pair ``pair`` of ``pairs`` (0-based), its bounds so far."""

    pair: int
    pairs: int
    cable: str
    link: str
    nodes: int
    lower_m: float
    upper_m: float
    elapsed_s: float


CancelFlag = Callable[[], bool] | object  # a callable, or anything with is_set() (Event)


def _cancelled(cancel) -> bool:
    if cancel is None:
        return False
    is_set = getattr(cancel, "is_set", None)
    return bool(is_set()) if is_set is not None else bool(cancel())


def verify_exact(
    spans: SpanSet,
    sweep: Sweep,
    options: ExactOptions | None = None,
    progress: Callable[[ExactProgress], None] | None = None,
    cancel: CancelFlag | None = None,
    span: Verification | None = None,
) -> ExactVerification:
    """Exact verdict for every (cable, link) pair, in cable-major order.

    spans : certified spans of the robot over the workspace (their robot and
        workspace define the cables and the pose box)
    sweep : the device and its motion
    span : span mode's results for the same inputs (computed when None)
    progress : called with an `ExactProgress` every ``progress_every`` nodes and at
        the end of each pair
    cancel : a callable returning True, or an object with ``is_set()`` (a
        threading.Event); checked at every node, raises `Cancelled`

    Pairs that span mode proved clear keep that verdict (lower bound from span
    mode, upper bound attained at the workspace centre) unless ``clearance``.
    """
    options = options or ExactOptions()
    start = time.perf_counter()
    deadline = start + options.time_limit_s
    if span is None:
        span = verify_spans(spans, sweep, options.span_options())
    if not spans.enclosure.certified:
        raise InputError("method", "exact mode needs certified spans (method 'certified')")
    robot, workspace = spans.robot, spans.workspace
    names = list(robot.names)
    link_names = [link.name for link in sweep.device.links]
    links = [LinkGeometry(link) for link in sweep.device.links]
    lower_box = np.asarray(sweep.lower, dtype=np.float64)
    upper_box = np.asarray(sweep.upper, dtype=np.float64)
    coeffs = sweep.motion_bounds(lower_box[None, :], upper_box[None, :])[0]  # (L, J)
    results = []
    total_nodes = 0
    for index, pair in enumerate(span.pairs):
        if _cancelled(cancel):
            raise Cancelled("exact verification cancelled")
        i, ell = names.index(pair.cable), link_names.index(pair.link)
        margin = float(robot.radii[i]) + options.safety_margin_m
        search = _PairSearch(
            spans=spans,
            cable=i,
            sweep=sweep,
            ell=ell,
            link=links[ell],
            coeff=coeffs[ell],
            margin=margin,
            floor=max(float(pair.lower_m), 0.0),
            options=options,
        )
        t_pair = time.perf_counter()

        def report(nodes, lower, upper, index=index, pair=pair):
            if progress is not None:
                progress(
                    ExactProgress(
                        index,
                        len(span.pairs),
                        pair.cable,
                        pair.link,
                        nodes,
                        lower,
                        upper,
                        time.perf_counter() - start,
                    )
                )

        if pair.verdict == "clear" and not options.clearance:
            centre_x = np.concatenate(
                [
                    0.5 * (workspace.position_min + workspace.position_max),
                    workspace.angle_center,
                ]
            )
            search.measure(centre_x, np.asarray(pair.witness, dtype=np.float64))
            lower, nodes = float(pair.lower_m), 0
        else:
            lower, nodes = search.run(deadline, report, cancel)
        # Re-measure the witness with the full segment–mesh distance: the search
        # keeps the distance from FCL's proposed cable point, which can exceed the
        # true distance at that pose by GJK's error.
        w = search.best
        search.measure(np.concatenate([w.position_m, w.angles_rad]), w.config)
        best = search.best
        upper = best.distance_m
        lower = min(lower, upper)
        if upper <= margin:
            verdict = "collision"
        elif lower > margin:
            verdict = "clear"
        else:
            verdict = "undecided"
        total_nodes += nodes
        results.append(
            ExactPairResult(
                cable=pair.cable,
                link=pair.link,
                verdict=verdict,
                lower_m=float(lower),
                upper_m=float(upper),
                margin_m=margin,
                witness=best,
                span_verdict=pair.verdict,
                span_lower_m=float(pair.lower_m),
                nodes=nodes,
                elapsed_s=time.perf_counter() - t_pair,
            )
        )
        report(nodes, float(lower), float(upper))
    return ExactVerification(
        pairs=tuple(results),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        nodes=total_nodes,
        span=span,
        options=options,
    )


# ------------------------------------------------------------ exact distances


def segment_mesh_closest(
    p0: np.ndarray, p1: np.ndarray, vertices: np.ndarray, triangles: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact distance between a segment and a triangle mesh, with the nearest points.

    p0, p1 : (3,) float; vertices : (V, 3) float; triangles : (T, 3) int
    returns : (distance, point on the segment, point on the mesh)

    The minimum over triangles of: 0 if the segment crosses the triangle
    (Möller–Trumbore with the parameter restricted to [0, 1]), else the smaller of
    the endpoints' distances to the triangle (Ericson's region test) and the
    segment's distances to the three edges (Ericson's segment–segment closest points).
    """
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    hit, t_hit = _segment_crossings(p0, p1, a, b, c)
    if hit.any():
        k = int(np.flatnonzero(hit)[0])
        point = p0 + t_hit[k] * (p1 - p0)
        return 0.0, point, point.copy()
    cands_s, cands_m = [], []
    for p in (p0, p1):
        cands_m.append(closest_points_on_triangles(p, a, b, c))
        cands_s.append(np.broadcast_to(p, a.shape))
    for e0, e1 in ((a, b), (b, c), (c, a)):
        s_pt, m_pt = _segment_segment_closest(p0, p1, e0, e1)
        cands_s.append(s_pt)
        cands_m.append(m_pt)
    ps = np.concatenate(cands_s)
    pm = np.concatenate(cands_m)
    d2 = np.einsum("ij,ij->i", ps - pm, ps - pm)
    k = int(np.argmin(d2))
    return float(np.sqrt(d2[k])), ps[k].copy(), pm[k].copy()


def _segment_crossings(p0, p1, a, b, c) -> tuple[np.ndarray, np.ndarray]:
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 0.0
    inv = 1.0 / np.where(ok, det, 1.0)
    s = p0 - a
    u = np.einsum("ij,ij->i", s, h) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)
    return hit, t


def _segment_segment_closest(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray]:
    """Closest points between segment p0p1 (3,) and segments q0q1 (k, 3) (Ericson 5.1.9)."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = float(d1 @ d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = r @ d1
    b = d2 @ d1
    with np.errstate(divide="ignore", invalid="ignore"):
        if a <= 0.0:
            s = np.zeros_like(e)
            t = np.where(e > 0, np.clip(f / e, 0.0, 1.0), 0.0)
        else:
            denom = a * e - b * b
            s = np.where(denom > 0, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
            t = np.where(e > 0, (b * s + f) / e, 0.0)
            low = t < 0
            high = t > 1
            s = np.where(low, np.clip(-c / a, 0.0, 1.0), s)
            s = np.where(high, np.clip((b - c) / a, 0.0, 1.0), s)
            t = np.clip(t, 0.0, 1.0)
    return p0 + s[:, None] * d1, q0 + t[:, None] * d2


def _project_on_segment(point, p0, d) -> tuple[np.ndarray, float]:
    dd = float(d @ d)
    t = 0.0 if dd <= 0 else min(max(float((point - p0) @ d) / dd, 0.0), 1.0)
    return p0 + t * d, t


# ---------------------------------------------------------------- the search


class _PairSearch:
    """Branch and bound of one (cable, link) pair over workspace × dependent joints."""

    def __init__(
        self,
        spans: SpanSet,
        cable: int,
        sweep: Sweep,
        ell: int,
        link: LinkGeometry,
        coeff: np.ndarray,
        margin: float,
        floor: float,
        options: ExactOptions,
    ) -> None:
        robot, ws = spans.robot, spans.workspace
        self.euler = robot.euler
        self.anchor = robot.base_anchors[cable]
        self.apex = robot.platform_anchors[cable]
        self.radius = float(robot.radii[cable])
        self.global_min = spans.enclosure.box_min[cable]
        self.global_max = spans.enclosure.box_max[cable]
        self.sweep = sweep
        self.ell = ell
        self.link = link
        self.verts = link.link.vertices
        self.tris = link.link.triangles
        self.fcl_link = link.coarse if link.coarse is not None else link.obj
        self.margin = margin
        self.floor = floor
        self.options = options
        self.base_q = 0.5 * (np.asarray(sweep.lower, float) + np.asarray(sweep.upper, float))
        lo_q, hi_q = np.asarray(sweep.lower, float), np.asarray(sweep.upper, float)
        self.dims = np.flatnonzero((coeff > 0) & (hi_q > lo_q))
        self.coeff = coeff
        self.lo0 = np.concatenate([ws.position_min, ws.angle_min, lo_q[self.dims]])
        self.hi0 = np.concatenate([ws.position_max, ws.angle_max, hi_q[self.dims]])
        self.split_dims = np.flatnonzero(self.hi0 > self.lo0)
        self.best: Witness | None = None
        scale = float(np.abs(link.hull).max()) + float(np.abs(self.global_min).max())
        scale += float(np.abs(self.global_max).max()) + float(np.abs(self.apex).max())
        self.scale = scale + 1.0
        self.oracle_slack = options.tolerance_m / 4

    # ---------------------------------------------------------- evaluation

    def _configs(self, q_dep: np.ndarray) -> np.ndarray:
        q = np.repeat(self.base_q[None, :], q_dep.shape[0], axis=0)
        q[:, self.dims] = q_dep
        return q

    def measure(self, x: np.ndarray, q: np.ndarray) -> float:
        """Exact distance at pose x = (p, θ) and configuration q (J,); keeps the best."""
        rot = self.euler.matrices(x[None, 3:6])[0]
        end = (self.anchor - x[:3]) @ rot
        tf = self.sweep.link_transforms(q[None, :])[0, self.ell]
        verts = self.verts @ tf[:3, :3].T + tf[:3, 3]
        d, ps, pl = segment_mesh_closest(self.apex, end, verts, self.tris)
        self._keep(d, x, q, ps, pl, rot)
        return d

    def _keep(self, d, x, q, ps, pl, rot) -> None:
        if self.best is None or d < self.best.distance_m:
            p = x[:3]
            self.best = Witness(
                position_m=p.copy(),
                angles_rad=x[3:6].copy(),
                config=np.asarray(q, dtype=np.float64).copy(),
                distance_m=float(d),
                cable_platform=np.asarray(ps, dtype=np.float64),
                link_platform=np.asarray(pl, dtype=np.float64),
                cable_base=p + rot @ ps,
                link_base=p + rot @ pl,
            )

    def evaluate(self, lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, float, float, float]]:
        """Sub-boxes (k, D) → [(lower, box loss, joint loss, |a − p_c|)]; updates the best."""
        k = lo.shape[0]
        x_c = 0.5 * (lo + hi)
        rots = self.euler.matrices(x_c[:, 3:6])
        ends = np.einsum("ki,kij->kj", self.anchor - x_c[:, :3], rots)  # A = Rᵀ(a − p)
        bmin, bmax = subbox_enclosure(
            self.anchor, self.euler, lo[:, :3], hi[:, :3], lo[:, 3:6], hi[:, 3:6]
        )
        bmin = np.maximum(bmin, self.global_min)
        bmax = np.minimum(bmax, self.global_max)
        q_c = self._configs(x_c[:, 6:])
        tfs = self.sweep.link_transforms(q_c)[:, self.ell]
        # Motion bound (MATH.md §4–5), half-widths widened to cover the centre rounding.
        qlo, qhi = lo[:, 6:], hi[:, 6:]
        half_q = 0.5 * (qhi - qlo) + _HALF_ULPS * EPS * (np.abs(qlo) + np.abs(qhi))
        full_lo, full_hi = self._configs(qlo), self._configs(qhi)
        mb = self.sweep.motion_bounds(full_lo, full_hi)[:, self.ell][:, self.dims]
        deltas = np.sum(mb * half_q, axis=1)
        out = []
        for j in range(k):
            out.append(
                self._evaluate_one(
                    x_c[j], q_c[j], rots[j], ends[j], tfs[j], bmin[j], bmax[j], float(deltas[j])
                )
            )
        return out

    def _evaluate_one(self, x, q, rot, end, tf, bmin, bmax, delta):
        """(lower, box loss, joint loss, |a − p_c|) of one node; updates the best."""
        apex = self.apex
        d_vec = end - apex
        vn = float(np.linalg.norm(self.anchor - x[:3]))
        cap = fcl_adapter.capsule_between(apex, end, self.radius)
        fcl_adapter.set_transform(self.fcl_link, tf)
        d_fcl, pa, pb = fcl_adapter.distance(cap, self.fcl_link)
        sa, _ = _project_on_segment(pa, apex, d_vec)
        sb, _ = _project_on_segment(pb, apex, d_vec)
        # FCL's nearest-point order is not reliable: the cable's is the one nearer the axis.
        if np.sum((pa - sa) ** 2) <= np.sum((pb - sb) ** 2):
            s_axis, y = sa, pb
        else:
            s_axis, y = sb, pa
        best = np.inf if self.best is None else self.best.distance_m
        ps = pl = None
        if d_fcl <= _FCL_CONTACT_M:
            verts = self.verts @ tf[:3, :3].T + tf[:3, 3]
            dist, ps, pl = segment_mesh_closest(apex, end, verts, self.tris)
            self._keep(dist, x, q, ps, pl, rot)
            if dist == 0.0:
                return 0.0, 0.0, delta, vn
        elif float(np.linalg.norm(y - s_axis)) < best:
            # Attained: a point of the cable axis against the exact mesh.
            verts = self.verts @ tf[:3, :3].T + tf[:3, 3]
            a, b, c = (verts[self.tris[:, m]] for m in range(3))
            near = closest_points_on_triangles(s_axis, a, b, c)
            d2 = np.einsum("ij,ij->i", near - s_axis, near - s_axis)
            m = int(np.argmin(d2))
            dist, ps, pl = float(np.sqrt(d2[m])), s_axis, near[m]
            self._keep(dist, x, q, ps, pl, rot)
        n = pl - ps if ps is not None and float(np.linalg.norm(pl - ps)) > 0 else y - s_axis
        norm = float(np.linalg.norm(n))
        if norm <= 0:
            return self.floor, 0.0, delta, vn
        n = n / norm
        plane, poly_max = self._plane_bound(n, tf, bmin, bmax)
        lower = plane - delta
        box_loss = poly_max - max(float(n @ apex), float(n @ end))
        if self.options.span_oracle and lower <= self._threshold():
            lower = max(lower, self._oracle_bound(tf, bmin, bmax) - delta)
        return max(lower, self.floor, 0.0), box_loss, delta, vn

    def _plane_bound(self, n, tf, bmin, bmax) -> tuple[float, float]:
        """min over link hull vertices of n·y − max over P(W′) of n·w (MATH.md §6).

        P(W′) = conv(B ∪ {b}): its support along n is the larger of n·b and n·w at
        the box corner furthest along n (exact vertex choice by the signs of n).
        """
        rot, t = tf[:3, :3], tf[:3, 3]
        link_min = float(np.min(self.link.hull @ (rot.T @ n))) + float(t @ n)
        corner = np.where(n > 0, bmax, bmin)
        poly_max = max(float(n @ self.apex), float(n @ corner))
        rounding = _PLANE_ROUNDING_ULPS * EPS * self.scale
        return link_min - poly_max - rounding, poly_max

    def _oracle_bound(self, tf, bmin, bmax) -> float:
        """span_polyhedron(B(W′), b_i) against the link at q_c by span mode's oracle."""
        poly = span_polyhedron(bmin, bmax, self.apex)
        oracle = PairOracle(SpanGeometry(poly), self.link, self.oracle_slack)
        return float(oracle.evaluate(tf)[0])

    def _threshold(self) -> float:
        """Lower bounds above this settle a node."""
        if self.options.clearance:
            best = np.inf if self.best is None else self.best.distance_m
            return best - self.options.tolerance_m
        return self.margin

    # ---------------------------------------------------------------- search

    def _split_axis(self, lo, hi, box_loss, joint_loss, vn) -> int:
        """The coordinate to halve. When the span of the sub-box reaches further
        along the certificate direction than the centre cable does (box loss) by
        more than the link can move (joint loss, δ), a workspace coordinate: the
        widest by its effect on A_i (h for a position, |a − p|·h for an angle);
        otherwise the joint coordinate with the largest c_j·h_j."""
        half = 0.5 * (hi - lo)
        w = half.copy()
        w[3:6] *= vn
        w[6:] *= self.coeff[self.dims]
        ws = self.split_dims[self.split_dims < 6]
        js = self.split_dims[self.split_dims >= 6]
        group = ws if (box_loss >= joint_loss and ws.size) or not js.size else js
        return int(group[np.argmax(w[group])])

    def run(self, deadline: float, report, cancel) -> tuple[float, int]:
        """Best-first search; returns (certified lower bound, nodes evaluated)."""
        opts = self.options
        tol = opts.tolerance_m
        lo0, hi0 = self.lo0[None, :], self.hi0[None, :]
        root = self.evaluate(lo0, hi0)[0]
        heap = [(root[0], 0, self.lo0, self.hi0, root[1], root[2], root[3])]
        counter, nodes = 1, 1
        margin = self.margin
        next_report = opts.progress_every
        while heap:
            low = heap[0][0]
            upper = self.best.distance_m
            if opts.clearance:
                if low >= upper - tol and (low > margin or upper <= margin):
                    break
            elif upper <= margin or low > margin:
                break
            if nodes >= opts.max_nodes or time.perf_counter() > deadline:
                break
            if self.split_dims.shape[0] == 0:
                break
            if _cancelled(cancel):
                raise Cancelled("exact verification cancelled")
            if nodes >= next_report:
                report(nodes, float(min(low, upper)), float(upper))
                next_report += opts.progress_every
            _, _, lo, hi, box_loss, joint_loss, vn = heapq.heappop(heap)
            axis = self._split_axis(lo, hi, box_loss, joint_loss, vn)
            mid = 0.5 * (lo[axis] + hi[axis])
            lo1, hi1 = lo.copy(), hi.copy()
            hi1[axis] = mid
            lo2, hi2 = lo.copy(), hi.copy()
            lo2[axis] = mid
            children = self.evaluate(np.stack([lo1, lo2]), np.stack([hi1, hi2]))
            for (bound, b_loss, j_loss, vn_c), c_lo, c_hi in zip(
                children, (lo1, lo2), (hi1, hi2), strict=True
            ):
                heapq.heappush(heap, (bound, counter, c_lo, c_hi, b_loss, j_loss, vn_c))
                counter += 1
            nodes += 2
        upper = self.best.distance_m
        lower = min(heap[0][0], upper) if heap else upper
        return float(lower), nodes
