"""A small design study for the study tests: the README's demo robot (four cables)
and a one-link probe (a box bar turning about the platform's z axis), whose mount
height ``devices[0].joints[0].origin.xyz[2]`` takes it from well below the platform
(every pair clear) to among the cables (contacts)."""

from __future__ import annotations

import copy
from typing import Any

from support.documents import DEMO_ROBOT

MOUNT_Z = "devices[0].joints[0].origin.xyz[2]"
TURN_MAX = "devices[0].joints[0].range_deg[1]"

PROBE = {
    "name": "probe",
    "units": "m",
    "links": [{"name": "bar", "mesh": {"box": [0.5, 0.04, 0.04], "origin": {"xyz": [0.25, 0, 0]}}}],
    "joints": [
        {
            "name": "turn",
            "type": "revolute",
            "parent": None,
            "child": "bar",
            "origin": {"xyz": [0.0, 0.0, -0.1]},
            "axis": [0, 0, 1],
            "range_deg": [0, 90],
        }
    ],
}


def base() -> dict[str, Any]:
    """The base design: demo robot, its default workspace, the probe."""
    return {"robot": copy.deepcopy(DEMO_ROBOT), "devices": [copy.deepcopy(PROBE)]}


def study(points: int = 8, seed: int = 3, **extra: Any) -> dict[str, Any]:
    """A Sobol' study of the probe's mount height and turn range."""
    return {
        "name": "probe mount",
        "base": base(),
        "parameters": [
            {"path": MOUNT_Z, "range": [-0.3, 0.6]},
            {"path": TURN_MAX, "range": [30.0, 360.0]},
        ],
        "sampler": {"kind": "sobol", "points": points, "seed": seed},
        **extra,
    }
