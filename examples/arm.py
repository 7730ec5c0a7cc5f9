"""Write the example arm: examples/arm/arm.urdf and its meshes (run from the repo root).

A URDF as a CAD export would give it: a base (a cylinder and a sphere), a boom that
turns continuously about the vertical (a mesh in millimetres, scaled by 0.001 in the
URDF), a gripper that tilts ±0.5 rad, and two fingers, the second
mimicking the first. Mounted at the platform's centre, the boom sweeps past the
anchors of the demo robot of docs/formats.md, so some turn angles hit cables.

    .venv/bin/python examples/arm.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from cablespan.geometry.io.mesh_files import export_mesh

OUT = Path(__file__).resolve().parent / "arm"

URDF = """<?xml version="1.0"?>
<robot name="example_arm">
  <link name="base_link">
    <collision>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.1"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
  </link>
  <link name="boom">
    <collision>
      <geometry>
        <mesh filename="package://example_arm/meshes/boom.stl" scale="0.001 0.001 0.001"/>
      </geometry>
    </collision>
  </link>
  <link name="gripper">
    <collision>
      <origin xyz="0.05 0 0"/>
      <geometry><box size="0.1 0.02 0.02"/></geometry>
    </collision>
  </link>
  <link name="finger_a">
    <collision><origin xyz="0.1 0 0"/><geometry><box size="0.03 0.01 0.01"/></geometry></collision>
  </link>
  <link name="finger_b">
    <collision><origin xyz="0.1 0 0"/><geometry><box size="0.03 0.01 0.01"/></geometry></collision>
  </link>
  <joint name="turn" type="continuous">
    <parent link="base_link"/><child link="boom"/>
    <origin xyz="0 0 0.12"/>
    <axis xyz="0 0 1"/>
  </joint>
  <joint name="tilt" type="revolute">
    <parent link="boom"/><child link="gripper"/>
    <origin xyz="0.4 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="0.5" effort="10" velocity="1"/>
  </joint>
  <joint name="finger_a" type="prismatic">
    <parent link="gripper"/><child link="finger_a"/>
    <origin xyz="0 0.01 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.02" effort="1" velocity="1"/>
  </joint>
  <joint name="finger_b" type="prismatic">
    <parent link="gripper"/><child link="finger_b"/>
    <origin xyz="0 -0.01 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.02" upper="0" effort="1" velocity="1"/>
    <mimic joint="finger_a" multiplier="-1"/>
  </joint>
</robot>
"""


def main() -> None:
    (OUT / "meshes").mkdir(parents=True, exist_ok=True)
    boom = trimesh.creation.box(extents=(400.0, 40.0, 40.0))
    boom.apply_translation([200.0, 0.0, 0.0])
    stl = export_mesh(np.asarray(boom.vertices) * 1e-3, boom.faces, "stl", units="mm")
    (OUT / "meshes" / "boom.stl").write_bytes(stl)
    (OUT / "arm.urdf").write_text(URDF, encoding="utf-8")
    print(f"wrote {OUT / 'arm.urdf'} and {OUT / 'meshes' / 'boom.stl'}")


if __name__ == "__main__":
    main()
