"""example-robot-data's robot description packages, as the Makefile installs them, and
real arms from them as a new user would verify them.

``SHARE`` is the package ``example-robot-data`` that every URDF there names in its
``package://example-robot-data/robots/...`` meshes (found through sysconfig, the cmeel
prefix of this environment, never a hard-coded path); ``ROBOTS`` its ``robots`` folder
(ur_description: UR5 with STL collision meshes; panda_description: 7 joints;
kinova_description: COLLADA meshes).

Arms (`ARMS`): the UR5 (6 joints) and the Panda (7 joints and a finger slide), each
hanging under CoGiRo's platform (`MOUNT`: 5 cm below it, upside down), read from their
URDFs as ``cablespan verify --device x.urdf`` reads them, against CoGiRo's default
workspace. Ranges: ``"full"`` (the URDF's joint limits) or ``"home30"`` (every joint
limited to ±30° about a home configuration, clipped to the URDF's limits).

Used by the tests (test_packages, test_collada*, test_arms*, test_browser_report, ...)
and by benchmarks/bench_arms.py and bench_report.py (which put tests/ on sys.path).
"""

from __future__ import annotations

import sysconfig
from pathlib import Path

import numpy as np
from cablespan.geometry.model.sweep import JointSweep

from cablespan.loaders import cogiro, default_workspace, load_urdf

SHARE = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
ROBOTS = SHARE / "robots"
PACKAGE = "example-robot-data"
UR5 = ROBOTS / "ur_description" / "urdf" / "ur5_robot.urdf"
PANDA = ROBOTS / "panda_description" / "urdf" / "panda.urdf"
KINOVA = ROBOTS / "kinova_description" / "robots" / "kinova.urdf"
KINOVA_MESHES = ROBOTS / "kinova_description" / "meshes"
MOUNT = (0.0, 0.0, -0.05, 180.0, 0.0, 0.0)  # hanging under the platform, upside down
# URDF (relative to the package's robots/ folder) and a home configuration (radians,
# the URDF's moving joints in order; None: the joint keeps its full range, as the
# Panda's finger, a prismatic joint of 4 cm): the UR5 elbow up, the Panda's ready pose.
ARMS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)),
    "panda": (
        "panda_description/urdf/panda.urdf",
        (0.0, -0.7854, 0.0, -2.3562, 0.0, 1.5708, 0.7854, None),
    ),
}
HOME_HALF_RAD = np.deg2rad(30.0)


def data_folder() -> Path:
    """example-robot-data's share folder (holding ``robots/``) in this environment."""
    if not ROBOTS.is_dir():
        raise FileNotFoundError("example-robot-data is not installed: run `make .venv/.installed`")
    return SHARE


def arm_sweep(name: str, ranges: str = "full"):
    """The arm's JointSweep hanging under the platform over ``ranges``."""
    rel, home = ARMS[name]
    root = data_folder()
    loaded = load_urdf(root / "robots" / rel, mesh_dir=root, mount=MOUNT)
    sweep = loaded.sweep
    if ranges == "full":
        return sweep
    if ranges != "home30":
        raise ValueError(f"ranges = {ranges!r}; expected 'full' or 'home30'")
    lower, upper = sweep.lower, sweep.upper
    if len(home) != lower.shape[0]:
        raise ValueError(f"{name}: {lower.shape[0]} moving joints, home has {len(home)}")
    free = np.array([h is None for h in home])
    home = np.array([0.0 if h is None else h for h in home], dtype=np.float64)
    lo = np.where(free, lower, np.maximum(lower, home - HOME_HALF_RAD))
    hi = np.where(free, upper, np.minimum(upper, home + HOME_HALF_RAD))
    return JointSweep(sweep.device, (lo, hi))


def arm(name: str):
    """The DeviceSweep of arm ``name`` (`ARMS`) hanging under the platform by `MOUNT`,
    over its full URDF ranges."""
    rel, _ = ARMS[name]
    root = data_folder()
    return load_urdf(root / "robots" / rel, mesh_dir=root, mount=MOUNT)


def arm_scene(name: str, ranges: str = "full"):
    """(robot, workspace, sweep): CoGiRo, its default workspace, the arm."""
    return cogiro(), default_workspace(), arm_sweep(name, ranges)


def locked_beyond(sweep: JointSweep, joints: int) -> JointSweep:
    """The same sweep with every coordinate after the first ``joints`` locked at the
    centre of its range (a zero-width range, never split): a chain of ``joints``
    moving joints, for the scaling curves."""
    lo, hi = sweep.lower.copy(), sweep.upper.copy()
    mid = 0.5 * (lo + hi)
    lo[joints:], hi[joints:] = mid[joints:], mid[joints:]
    return JointSweep(sweep.device, (lo, hi))


def subdivided(sweep: JointSweep, times: int) -> JointSweep:
    """The same sweep with every link's mesh subdivided ``times`` times (each time ×4
    triangles, the same surface), for the scaling curves."""
    import dataclasses

    import trimesh
    from cablespan.geometry.model.device import make_link

    links = []
    for link in sweep.device.links:
        mesh = trimesh.Trimesh(link.vertices, link.triangles, process=False)
        for _ in range(times):
            mesh = mesh.subdivide()
        links.append(make_link(link.name, mesh.vertices, mesh.faces))
    device = dataclasses.replace(sweep.device, links=tuple(links))
    return JointSweep(device, sweep.box)
