"""example-robot-data's robot description packages, as the Makefile installs them.

``SHARE`` is the package ``example-robot-data`` that every URDF there names in its
``package://example-robot-data/robots/...`` meshes (found through sysconfig, never a
hard-coded path); ``ROBOTS`` its ``robots`` folder (ur_description: UR5 with STL
collision meshes; panda_description: 7 joints; kinova_description: COLLADA meshes).
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
ROBOTS = SHARE / "robots"
PACKAGE = "example-robot-data"
UR5 = ROBOTS / "ur_description" / "urdf" / "ur5_robot.urdf"
PANDA = ROBOTS / "panda_description" / "urdf" / "panda.urdf"
KINOVA = ROBOTS / "kinova_description" / "robots" / "kinova.urdf"
KINOVA_MESHES = ROBOTS / "kinova_description" / "meshes"
# The stabilizer's mount of an arm under CoGiRo's platform: 5 cm below it, upside down.
MOUNT = (0.0, 0.0, -0.05, 180.0, 0.0, 0.0)
