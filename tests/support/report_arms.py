"""Real industrial arms from example-robot-data (installed into the venv by the
Makefile) hanging under CoGiRo's platform, for the report's tests and benchmark.

The package's data is found through ``importlib.metadata`` (the installed
distribution's ``cmeel.prefix``), never a hard-coded path. ``package://example-robot-data/...``
resolves under ``share/example-robot-data``.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

# (x, y, z) metres, (roll, pitch, yaw) degrees: the arm's base 5 cm below the
# platform centre, upside down (hanging).
MOUNT = (0.0, 0.0, -0.05, 180.0, 0.0, 0.0)
ARMS = {
    "ur5": "robots/ur_description/urdf/ur5_robot.urdf",
    "panda": "robots/panda_description/urdf/panda.urdf",
}


def data_root() -> Path:
    """``share/example-robot-data`` of the installed distribution (its files live
    under ``cmeel.prefix``), located through ``importlib.metadata``."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise RuntimeError(
            "example-robot-data is not installed (make .venv/.installed installs it)"
        ) from None
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not (root / "robots").is_dir():
        raise RuntimeError(f"example-robot-data has no robots under {root}")
    return root


def arm(name: str):
    """The DeviceSweep of arm ``name`` (`ARMS`) mounted by `MOUNT`."""
    import cablespan

    root = data_root()
    return cablespan.load_urdf(root / ARMS[name], mesh_dir=root, mount=MOUNT)
