"""Cable spans: the certified (or sampled) polyhedron of every cable over a workspace.

This is the library entry point of the span computation and its JSON form.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from cablespan.geometry.limits import default
from cablespan.geometry.model.robot import Robot
from cablespan.geometry.model.workspace import Workspace
from cablespan.geometry.spans.enclosure import Enclosure, enclose
from cablespan.geometry.spans.polyhedron import SpanPolyhedron, span_polyhedron
from cablespan.geometry.tolerances import DEFAULT, Tolerances


@dataclass(frozen=True)
class SpanSet:
    """One span polyhedron per cable, in robot cable order."""

    robot: Robot
    workspace: Workspace
    enclosure: Enclosure
    polyhedra: tuple[SpanPolyhedron, ...]

    @property
    def certified(self) -> bool:
        return self.enclosure.certified

    def to_dict(self) -> dict[str, Any]:
        """The machine format: ``{"method", "certified", "spans": [...]}``.

        A point x lies in span k iff normal · (x − point) <= 0 for every face.
        """
        enc = self.enclosure
        spans = []
        for i, poly in enumerate(self.polyhedra):
            spans.append(
                {
                    "cable": self.robot.names[i],
                    "apex": poly.apex.tolist(),
                    "box": {"min": poly.box_min.tolist(), "max": poly.box_max.tolist()},
                    "attained_box": {
                        "min": enc.attained_min[i].tolist(),
                        "max": enc.attained_max[i].tolist(),
                    },
                    "certified_gap": float(enc.gap[i]),
                    "visible_faces": list(poly.visible_faces),
                    "coplanar_faces": list(poly.coplanar_faces),
                    "case": poly.case,
                    "padded": poly.padded,
                    "vertices": poly.vertices.tolist(),
                    "faces": [
                        {
                            "vertices": list(face),
                            "normal": poly.normals[k].tolist(),
                            "point": poly.points[k].tolist(),
                        }
                        for k, face in enumerate(poly.faces)
                    ],
                    "volume": poly.volume,
                }
            )
        return {
            "robot": self.robot.name,
            "method": enc.method,
            "certified": enc.certified,
            "tolerance_m": None if np.isnan(enc.tolerance_m) else enc.tolerance_m,
            "samples_per_axis": round(enc.poses ** (1 / 6)) if enc.poses else None,
            "nodes": enc.nodes,
            "poses": enc.poses,
            "spans": spans,
        }


def compute_spans(
    robot: Robot,
    workspace: Workspace,
    method: str = "certified",
    samples: int = default("samples"),
    tolerances: Tolerances = DEFAULT,
    checkpoint: Callable[[], None] | None = None,
) -> SpanSet:
    """Span polyhedra P_i = conv(B_i ∪ {b_i}) for every cable (docs/math.md §3).

    With ``method="certified"`` every cable position over the continuous workspace
    lies in its polyhedron; with ``"sampled"`` only those at grid poses do.
    ``checkpoint`` is called between steps of the enclosure and may raise to stop it.
    """
    enc = enclose(robot, workspace, method, samples, tolerances, checkpoint)
    polys = tuple(
        span_polyhedron(enc.box_min[i], enc.box_max[i], robot.platform_anchors[i], tolerances)
        for i in range(robot.n_cables)
    )
    return SpanSet(robot, workspace, enc, polys)
