"""The vocabulary of the JSON documents: every key each parser reads, and the values
of its enumerated fields, one table per document.

The parsers (`cablespan.geometry.model.robot.robot_from_dict`,
`cablespan.geometry.model.workspace.workspace_from_dict`,
`cablespan.geometry.io.device_document.device_from_dict`,
`cablespan.geometry.model.sweep.sweep_from_dict`) read exactly these keys; the
edge's published formats (`cablespan.service.formats`) declare exactly these fields,
and a test compares the two. Tuples, not sets: error messages list them in this order.
Light on purpose (no numpy, no trimesh): the edge imports it at start-up.
"""

from __future__ import annotations

# Length units: metres per unit. Every array inside cablespan is in metres; files and
# documents name their unit (STL and OBJ carry none).
UNIT_SCALE = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254}
# Mesh file formats a device may reference (read case-insensitively, a leading dot ignored).
# COLLADA (dae) and GLB carry their unit; glTF only with its buffers embedded (data URIs).
MESH_FORMATS = ("stl", "obj", "ply", "glb", "gltf", "off", "dae")
# Formats whose files carry their length unit: a document's ``units`` defaults to metres.
SELF_SCALED_FORMATS = ("glb", "gltf", "dae")

# ------------------------------------------------------------------ robot and workspace
# Unknown keys of a robot, cable, workspace or range are refused, naming the key.
ROBOT_KEYS = ("name", "description", "units", "euler", "cables", "cable_radius_assumed")
# Read by the edge, not by robot_from_dict: the workspace of a request that gives none,
# and the platform's body of an interference check that gives none.
ROBOT_EDGE_KEYS = ("default_workspace", "platform_body")
# Read by nothing, allowed: notes (the shipped CoGiRo file carries them).
ROBOT_NOTE_KEYS = ("euler_note", "platform")
ROBOT_UNITS = ("m",)
CABLE_KEYS = ("name", "base_anchor", "platform_anchor", "radius")
WORKSPACE_KEYS = ("position", "orientation")
# Read by the edge: where a robot's default_workspace comes from (a note of the result).
WORKSPACE_EDGE_KEYS = ("source",)
WORKSPACE_NOTE_KEYS = ("note",)
RANGE_KEYS = ("min", "max")

# ------------------------------------------------------------------ device
# Unknown keys of a device document are refused, naming the key.
DEVICE_KEYS = ("name", "description", "units", "links", "joints", "sweep")
LINK_KEYS = ("name", "mesh", "meshes")
JOINT_KEYS = (
    "name", "type", "parent", "child", "origin", "axis", "range_deg", "range", "mimic"
)  # fmt: skip
# Joint types of the JSON and URDF documents; "continuous" becomes a revolute joint
# over [−π, π] with ``continuous=True``.
DOCUMENT_JOINT_TYPES = ("fixed", "revolute", "continuous", "prismatic")
MIMIC_KEYS = ("joint", "multiplier", "offset")
ORIGIN_KEYS = ("xyz", "rpy_deg")
# One shape of a link: the key naming its kind -> every key that kind takes.
MESH_KEYS = {
    "vertices": ("vertices", "triangles", "units", "origin", "scale"),
    "data_base64": ("data_base64", "format", "units", "origin", "scale"),
    "file": ("file", "format", "units", "origin", "scale"),
    "upload": ("upload", "format", "units", "origin", "scale"),
    "box": ("box", "units", "origin"),
    "cylinder": ("cylinder", "units", "origin"),
    "sphere": ("sphere", "units", "origin"),
}
# Keys a shape kind cannot do without (an inline mesh needs its triangles; bytes
# without a file name need their format).
MESH_REQUIRED = {
    "vertices": ("vertices", "triangles"),
    "data_base64": ("data_base64", "format"),
    "file": ("file",),
    "upload": ("upload", "format"),
    "box": ("box",),
    "cylinder": ("cylinder",),
    "sphere": ("sphere",),
}
CYLINDER_KEYS = ("radius", "length")
SPHERE_KEYS = ("radius",)

# ------------------------------------------------------------------ sweep
SWEEP_TYPES = ("joints", "keyframes")
JOINT_SWEEP_KEYS = ("type",)
KEYFRAME_SWEEP_KEYS = ("type", "units", "poses", "joint_values")
POSE_KEYS = ("xyz", "rpy_deg")
