"""The pairs that a spent time cap leaves unreached: certified bounds without a search.

``time_limit_s`` covers a whole request (docs/exact.md §6.3): a deadline passed down
to every device, step and pair. A device whose search would start after the deadline
is not searched, yet each of its pairs is still reported, so that the result holds
every pair and says what the cap left open. Its interval is [0, d]:

* 0 bounds every distance from below (a distance is never negative);
* d is the exact distance between the cable and the link at one pose and
  configuration of the verification (the workspace centre, the sweep's centre
  configuration): a distance attained, hence an upper bound of the minimum over the
  workspace and the sweep. The cable at that pose lies inside its span, so d also
  bounds span mode's span–link minimum from above.

The verdict follows from the bounds as everywhere: a collision (exact mode) or a
contact (span mode) when d is within the margin, otherwise undecided; never clear.
One segment–mesh distance per pair: milliseconds for a device whose search set-up
alone (link hulls, FCL objects, piece trees) takes a tenth of a second.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from cablespan.geometry.kernels.distance import segments_mesh_nearest, triangle_spheres
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import VerifyOptions
from cablespan.geometry.span_mode.results import PairResult, Verification
from cablespan.geometry.spans.span_set import SpanSet


@dataclass(frozen=True, eq=False)
class CentreMeasure:
    """The exact distance of one (cable, link) pair at the centre pose.

    position_m : (3,) platform position, base frame; angles_rad : (3,) Euler angles
    config : (J,) configuration (the sweep's ``names`` order)
    distance_m : exact distance between the cable axis and the link mesh
    cable_platform, link_platform : (3,) the nearest points, platform frame
    rotation : (3, 3) the platform's rotation at the pose
    """

    position_m: np.ndarray
    angles_rad: np.ndarray
    config: np.ndarray
    distance_m: float
    cable_platform: np.ndarray
    link_platform: np.ndarray
    rotation: np.ndarray


def centre_measures(spans: SpanSet, sweep: Sweep) -> list[list[CentreMeasure]]:
    """``[cable][link]``: each pair's exact distance at the workspace centre and the
    sweep's centre configuration, the cable running from its platform anchor to
    its base anchor seen from the platform, R(θ)ᵀ(b_i − p)."""
    robot, ws = spans.robot, spans.workspace
    position = 0.5 * (ws.position_min + ws.position_max)
    angles = np.asarray(ws.angle_center, dtype=np.float64)
    rot = robot.euler.matrices(angles[None])[0]
    q = 0.5 * (np.asarray(sweep.lower, dtype=np.float64) + np.asarray(sweep.upper, np.float64))
    tfs = sweep.link_transforms(q[None])[0]
    p0 = np.ascontiguousarray(robot.platform_anchors, dtype=np.float64)
    p1 = np.ascontiguousarray((robot.base_anchors - position) @ rot)  # rows Rᵀ(b_i − p)
    columns = []  # per link: the distances and nearest points of every cable at once
    for link, tf in zip(sweep.device.links, tfs, strict=True):
        vertices = np.ascontiguousarray(link.vertices @ tf[:3, :3].T + tf[:3, 3])
        triangles = np.ascontiguousarray(link.triangles, dtype=np.int64)
        centroids, radii = triangle_spheres(vertices, triangles)
        columns.append(segments_mesh_nearest(p0, p1, vertices, triangles, centroids, radii))
    out = []
    for i in range(len(robot.names)):
        row = []
        for d, s_pts, m_pts in columns:
            row.append(CentreMeasure(position, angles, q, float(d[i]), s_pts[i], m_pts[i], rot))
        out.append(row)
    return out


def unreached_spans(
    spans: SpanSet, sweep: Sweep, options: VerifyOptions, started: float | None = None
) -> Verification:
    """Span mode's result for a device the deadline left unsearched: every pair with
    the interval [0, d] of `centre_measures`, verdict "contact" when d is within the
    margin and "undecided" otherwise, stop_reason "time", no node, ``reached`` False."""
    start = time.perf_counter() if started is None else started
    robot = spans.robot
    measures = centre_measures(spans, sweep)
    pairs = []
    for i, row in enumerate(measures):
        margin = float(robot.radii[i]) + options.safety_margin_m
        for link, m in zip(sweep.device.links, row, strict=True):
            pairs.append(
                PairResult(
                    cable=str(robot.names[i]),
                    link=link.name,
                    verdict="contact" if m.distance_m <= margin else "undecided",
                    lower_m=0.0,
                    upper_m=float(m.distance_m),
                    margin_m=margin,
                    witness=m.config.copy(),
                    nearest_span=np.array(m.cable_platform, dtype=np.float64),
                    nearest_link=np.array(m.link_platform, dtype=np.float64),
                    nodes=0,
                    queries=0,
                    stop_reason="time",
                    reached=False,
                )
            )
    return Verification(
        pairs=tuple(pairs),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        queries=0,
        options=options,
    )
