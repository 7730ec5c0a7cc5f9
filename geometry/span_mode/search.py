"""Certified clearance between every cable span and every link of a moving device.

For cable i and link ℓ the question is m = min over configurations q of the sweep
of dist(P_i, link_ℓ(q)). It is answered as a certified interval [lower, upper]
by best-first branch and bound over the configuration box (docs/math.md §4–6):

* upper: at a sub-box's centre q_c, FCL's nearest point y on the link is a point
  of link_ℓ(q_c); its exact distance to P_i (cablespan.geometry.kernels.distance, no FCL) is an
  attained value, hence an upper bound on m.
* lower at q_c (docs/math.md §6): with n the unit vector between FCL's nearest points,
  g = min over link hull vertices of n·y − max over span vertices of n·w is a
  lower bound on the distance whatever GJK's error (the plane separates the two
  convex hulls). For a convex link n is refined by alternating the link's
  extreme vertex along −n and its exact closest span point, warm-started from
  the parent sub-box's direction (FCL is asked only at the root and when the
  warm start leaves a gap). A non-convex link is split into clusters of
  triangles, each certified by its own plane or halfspace bound, so the bound
  stays tight. A link vertex inside P_i (halfspace test) means distance 0.
  A non-convex link is first bounded by its hull (docs/math.md §9): the same
  certificate on its hull vertices, with upper bounds attained at points of the
  mesh; its triangles are asked only where the hull does not settle the placement,
  so a big CAD link costs what a convex one does wherever its hull is clear.
  Where the clusters stay weak (the span passes through a hole of the link
  without touching it: a cluster's hull then holds part of the span), the exact
  distance between P_i and the link's surface at q_c (docs/math.md §8) is both
  bounds, rounded outward; it costs nothing where the clusters are tight.
* lower over the sub-box q_c ± h (docs/math.md §5): every point of the link moves at
  most δ = Σ_j c_ℓj h_j (the sweep's proven motion bound), so m ≥ g − δ.
  When the link turns about one fixed axis (one revolute coordinate), the arc's
  extreme itself bounds the sub-box q_c ± h: along n each hull vertex moves on a
  sinusoid, so L(n) = min over hull vertices and |φ| <= h of n·y(φ) is exact
  (`swept_extremes`, docs/exact.md §1) and m ≥ L(n) − max n·w: a bound that is
  tight at the root for most pairs, so the search closes with few nodes. When
  the coordinates are joints of the link's chain, the second-order bound of
  docs/exact.md §7 on the hull vertices (docs/math.md §5) does the same for
  chains of several joints.

Sub-boxes whose lower bound is within the tolerance of the best upper bound are
settled; the search stops when the interval is closed to the tolerance and the
verdict is decided, or the budget runs out (verdict ``undecided``).

Verdicts, with margin = cable radius + safety margin: ``clear`` when
lower > margin (never wrong), ``contact`` when upper <= margin (the link enters
the span grown by the margin: a possible collision, refined by exact mode),
``undecided`` otherwise.

No use of `fcl.continuousCollide` (unsound in python-fcl 0.7).

Modules: `results` (PairResult, Verification), `link_geometry` (what is built once
per span and link), `oracle` and `contact` (bounds at one placement), `pair_search`
(the branch and bound of one pair), and this one (every pair of a verification).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from cablespan.geometry.derived_cache import cached
from cablespan.geometry.model.motion import SweepMotion
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import VerifyOptions
from cablespan.geometry.span_mode.contact import recheck
from cablespan.geometry.span_mode.link_geometry import LinkGeometry, SpanGeometry
from cablespan.geometry.span_mode.oracle import PairOracle
from cablespan.geometry.span_mode.pair_search import PREPASS_CLOSING_NODES, search_pair
from cablespan.geometry.span_mode.results import VERDICTS, PairResult, Verification
from cablespan.geometry.spans.polyhedron import SpanPolyhedron
from cablespan.geometry.spans.span_set import SpanSet

__all__ = [
    "PREPASS_CLOSING_NODES",
    "PREPASS_MESH_TRIANGLES",
    "VERDICTS",
    "LinkGeometry",
    "PairOracle",
    "PairResult",
    "SpanGeometry",
    "Verification",
    "VerifyOptions",
    "verify",
    "verify_spans",
]

# Exact mode's pre-pass: triangles per pair that a non-convex link's full-mesh bounds
# may visit (each placement costs the link's triangle count) where its hull does not
# decide the pair; beyond them the pair is left to the exact search. About 50
# placements of a 1,300-triangle link, none of a 100,000-triangle one.
PREPASS_MESH_TRIANGLES = 65_536


def verify_spans(
    spans: SpanSet,
    sweep: Sweep,
    options: VerifyOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    prepass: bool = False,
    deadline: float | None = None,
) -> Verification:
    """`verify` on a SpanSet: its polyhedra, cable names and cable radii.

    deadline : a `time.perf_counter` value that overrides ``options.time_limit_s``
        (a request's time cap passed down, docs/exact.md §6.3); already past on
        entry, no pair is searched: each is reported unreached with the bounds of
        `cablespan.geometry.span_mode.unreached`.
    """
    if deadline is not None and time.perf_counter() >= deadline:
        from cablespan.geometry.span_mode.unreached import unreached_spans

        return unreached_spans(spans, sweep, options or VerifyOptions())
    return verify(
        spans.polyhedra,
        spans.robot.names,
        spans.robot.radii,
        sweep,
        options,
        progress,
        certified=spans.certified,
        prepass=prepass,
        deadline=deadline,
    )


def verify(
    polyhedra: Sequence[SpanPolyhedron],
    cable_names: Sequence[str],
    cable_radii: np.ndarray,
    sweep: Sweep,
    options: VerifyOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    certified: bool = True,
    prepass: bool = False,
    deadline: float | None = None,
) -> Verification:
    """Certified clearance for every (cable, link) pair, in cable-major order.

    polyhedra : one convex span per cable (halfspace and vertex form)
    cable_names : (n,) names; cable_radii : (n,) float, metres
    sweep : the device and its motion (configuration box and motion bounds)
    progress : called as progress(pairs_done, pairs_total)
    certified : the polyhedra hold every cable position of the workspace; when not
        (sampled spans) a pair that would be "clear" is "uncertified"
    prepass : exact mode's pre-pass (docs/math.md §9): a pair stops once its verdict
        is decided and either its interval is closed or it has used
        `PREPASS_CLOSING_NODES` nodes (the interval may stay wider), an undecided
        pair stops at `PREPASS_MAX_NODES` nodes (within ``options.max_nodes``), and a
        non-convex link's mesh is searched beyond its hull for at most
        `PREPASS_MESH_TRIANGLES` triangles per pair; a pair whose hull does not
        settle it then stops "undecided", left to the exact search. Verdicts and
        bounds stay certified.
    deadline : a `time.perf_counter` value that overrides ``options.time_limit_s``
        (the safety cap of a whole request); the pairs it cuts stop with "time"
    """
    options = options or VerifyOptions()
    start = time.perf_counter()
    if deadline is None:
        deadline = start + options.time_limit_s
    links = [cached(link, LinkGeometry) for link in sweep.device.links]
    span_geoms = [cached(p, SpanGeometry) for p in polyhedra]
    motion = cached(sweep, SweepMotion)
    lower_box, upper_box, coeffs = motion.lower, motion.upper, motion.coeffs
    rows = []
    total = len(span_geoms) * len(links)
    queries = 0
    for i, span in enumerate(span_geoms):
        margin = float(cable_radii[i]) + options.safety_margin_m
        for ell, link in enumerate(links):
            budget = PREPASS_MESH_TRIANGLES if prepass else None
            oracle = PairOracle(span, link, options.tolerance_m / 4, budget, margin)
            res = search_pair(
                oracle,
                sweep,
                ell,
                coeffs[ell],
                motion,
                lower_box,
                upper_box,
                margin,
                options,
                deadline,
                prepass,
            )
            queries += oracle.queries
            if res["verdict"] == "clear" and not certified:
                res["verdict"] = "uncertified"
            rows.append((oracle, ell, margin, str(cable_names[i]), res))
            if progress is not None:
                progress(len(rows), total)
    # Each witness's nearest points re-checked at its configuration, placed through the
    # whole kinematic chain (one call per link for all its cables).
    for ell in range(len(links)):
        mine = [row for row in rows if row[1] == ell]
        if mine:
            qs = np.stack([np.asarray(row[4]["witness"], dtype=np.float64) for row in mine])
            tfs = sweep.link_transforms(qs)[:, ell]
            for (oracle, _, _, _, res), tf in zip(mine, tfs, strict=True):
                res["nearest_span"], res["nearest_link"] = recheck(
                    oracle.span,
                    oracle.link,
                    oracle.rounding,
                    tf,
                    res["nearest_span"],
                    res["nearest_link"],
                    res["upper_m"],
                )
    results = [
        PairResult(
            cable=name, link=oracle.link.link.name, margin_m=margin, queries=oracle.queries, **res
        )
        for oracle, _, margin, name, res in rows
    ]
    return Verification(
        pairs=tuple(results),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        queries=queries,
        options=options,
    )
