"""Request bodies shared by the edge tests: the four inputs that gave a 500 before
issue 8 (each must now be a 422 naming its field) and small valid documents."""

from __future__ import annotations

import base64

from cablespan.service.documents import default_device_mesh

TETRA = {
    "vertices": [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],
    "triangles": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
}
STILL = {"min": [0, 0, 0], "max": [0, 0, 0]}
SMALL_ROBOT = {
    "name": "tiny",
    "cables": [
        {"name": "a", "base_anchor": [-2, -2, 3], "platform_anchor": [-0.1, -0.1, 0]},
        {"name": "b", "base_anchor": [2, 2, 3], "platform_anchor": [0.1, 0.1, 0]},
    ],
}
SMALL_WORKSPACE = {
    "position": {"min": [-0.2, -0.2, 1.0], "max": [0.2, 0.2, 1.2]},
    "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
}


def device(joints: list | None = None, mesh: dict | None = None) -> dict:
    """A one-link device (a 10 cm tetrahedron 0.5 m below the platform)."""
    return {
        "name": "probe",
        "units": "m",
        "links": [{"name": "tip", "mesh": mesh or TETRA}],
        "joints": joints
        or [{"name": "mount", "type": "fixed", "child": "tip", "origin": {"xyz": [0, 0, -0.5]}}],
    }


def truncated_stl_base64() -> str:
    stl = default_device_mesh({"file": "arm_x.stl"}, "mesh")
    return base64.b64encode(stl[: len(stl) // 2 + 7]).decode()


# (name, route, body, loc of the field, text in its message): the former 500s.
FORMER_500S = [
    (
        "workspace of ±1e103 m (sampled volume overflowed to inf)",
        "/v1/spans",
        {
            "method": "sampled",
            "samples": 2,
            "workspace": {
                "position": {"min": [-1e103] * 3, "max": [1e103] * 3},
                "orientation": STILL,
            },
        },
        ["body", "workspace", "position", "min", 0],
        "magnitude cap",
    ),
    (
        "base anchor at 1e300 m",
        "/v1/spans",
        {
            "method": "sampled",
            "samples": 2,
            "robot": {
                "cables": [
                    {"name": "a", "base_anchor": [1e300, 0, 3], "platform_anchor": [0, 0, 0]}
                ]
            },
        },
        ["body", "robot", "cables", 0, "base_anchor", 0],
        "magnitude cap",
    ),
    (
        "triangle index 2**70 (OverflowError)",
        "/v1/verify",
        {"devices": [device(mesh={**TETRA, "triangles": [[0, 1, 2**70], [0, 1, 3]]})]},
        ["body", "devices", 0, "links", 0, "mesh", "triangles", 0, 2],
        "magnitude cap",
    ),
    (
        "fixed joint origin.xyz 1e300 (numba TypingError)",
        "/v1/verify",
        {
            "devices": [
                device(
                    [
                        {
                            "name": "m",
                            "type": "fixed",
                            "child": "tip",
                            "origin": {"xyz": [1e300, 0, 0]},
                        }
                    ]
                )
            ]
        },
        ["body", "devices", 0, "joints", 0, "origin", "xyz", 0],
        "magnitude cap",
    ),
    (
        "prismatic range ±1e300 (numba TypingError)",
        "/v1/verify",
        {
            "devices": [
                device(
                    [
                        {
                            "name": "slide",
                            "type": "prismatic",
                            "child": "tip",
                            "axis": [1, 0, 0],
                            "range": [-1e300, 1e300],
                        }
                    ]
                )
            ]
        },
        ["body", "devices", 0, "joints", 0, "range", 0],
        "magnitude cap",
    ),
    (
        "truncated STL (No module named 'charset_normalizer')",
        "/v1/verify",
        {
            "devices": [
                device(mesh={"data_base64": truncated_stl_base64(), "format": "stl", "units": "mm"})
            ]
        },
        ["body", "devices", 0, "links", 0, "mesh"],
        "STL",
    ),
]
