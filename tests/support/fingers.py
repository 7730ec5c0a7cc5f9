"""The registry's FingerEdu package (robot_properties_fingers: a URDF with STL meshes)
as the URDF tests use it: where it is installed, how it hangs under the platform, its
forward kinematics written from the URDF's numbers, and the two-cable robot and
workspace it is verified against."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from support.frames import hom, rot_x, rot_y, rpy

SPEC = importlib.util.find_spec("robot_properties_fingers")  # not imported: it needs pin
assert SPEC is not None, "robot_properties_fingers is not installed: run `make .venv/.installed`"
PACKAGE = Path(SPEC.submodule_search_locations[0])
URDF = PACKAGE / "urdf" / "edu" / "fingeredu.urdf"
MOUNT = (0.0, 0.0, -0.5, 180.0, 0.0, 0.0)  # hanging 0.5 m below the platform, upside down
# Two cables whose spans pass beside a device hanging below the platform.
ROBOT = {
    "name": "pair",
    "euler": "XYZ",
    "cables": [
        {"name": "left", "base_anchor": [-2.0, -1.5, 3.0], "platform_anchor": [-0.2, -0.15, 0.1]},
        {"name": "right", "base_anchor": [2.0, 1.5, 3.0], "platform_anchor": [0.2, 0.15, 0.1]},
    ],
}
WORKSPACE = {
    "position": {"min": [-0.5, -0.4, 1.0], "max": [0.5, 0.4, 1.6]},
    "orientation": {"min": [-10, -10, -15], "max": [10, 10, 15]},
}


def hand_fk(q1: float, q2: float, q3: float) -> dict[str, np.ndarray]:
    """tf_platform_link of the four links with geometry, from the URDF's numbers,
    mounted by MOUNT."""
    mount = hom(rpy(*np.radians(MOUNT[3:])), MOUNT[:3])
    base = mount @ hom(xyz=(0, 0, 0.283))  # base_to_finger (fixed)
    upper = base @ hom(rot_x(-q1))  # axis -x
    middle = upper @ hom(xyz=(0, -0.014, 0)) @ hom(rot_y(q2))
    lower = middle @ hom(xyz=(0, -0.03745, -0.16)) @ hom(rot_y(q3))
    return {
        "finger_base_link": base,
        "finger_upper_link": upper,
        "finger_middle_link": middle,
        "finger_lower_link": lower,
    }
