"""xacro devices: ``.xacro`` / ``.urdf.xacro`` files expanded by the registry's xacro
package (it imports and runs without ROS), ``$(find pkg)`` answered from the package
roots, ``<xacro:arg>`` values from ``--xacro-arg``; a failed expansion says what failed
and how to expand by hand (exit 2, never a traceback).
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.service.cli import main

import cablespan

ARM = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="xarm">
  <xacro:arg name="length" default="0.5"/>
  <xacro:property name="arm_length" value="$(arg length)"/>
  <xacro:include filename="$(find parts_pkg)/urdf/link.xacro"/>
  <link name="base"><collision><geometry>
    <mesh filename="package://parts_pkg/meshes/box.stl"/></geometry></collision></link>
  <xacro:arm_link name="arm" length="${arm_length}"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="1"/></joint>
</robot>
"""
MACRO = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:macro name="arm_link" params="name length">
    <link name="${name}"><collision><origin xyz="0 0 ${length/2}"/>
      <geometry><box size="0.1 0.1 ${length}"/></geometry></collision></link>
  </xacro:macro>
</robot>
"""
ROBOT = {
    "name": "demo",
    "cable_radius_assumed": 0.003,
    "cables": [
        {"name": f"c{k}", "base_anchor": [sx * 2.0, sy * 1.5, 3.0],
         "platform_anchor": [sx * 0.2, sy * 0.15, 0.1]}
        for k, (sx, sy) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)])
    ],
    "default_workspace": {
        "position": {"min": [-0.2, -0.2, 1.2], "max": [0.2, 0.2, 1.4]},
        "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
    },
}  # fmt: skip


@pytest.fixture
def files(tmp_path: Path) -> Path:
    parts = tmp_path / "src" / "parts"
    (parts / "urdf").mkdir(parents=True)
    (parts / "meshes").mkdir()
    (parts / "package.xml").write_text("<package><name>parts_pkg</name></package>")
    (parts / "urdf" / "link.xacro").write_text(MACRO)
    box = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    (parts / "meshes" / "box.stl").write_bytes(box.export(file_type="stl"))
    (tmp_path / "arm.urdf.xacro").write_text(ARM)
    (tmp_path / "robot.json").write_text(json.dumps(ROBOT))
    return tmp_path


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def arm_length(device) -> float:
    arm = next(link for link in device.links if link.name == "arm")
    return float(np.ptp(arm.vertices[:, 2]))


def test_xacro_imports_without_ros():
    import xacro

    assert hasattr(xacro, "process_file")


def test_find_and_args_expand_through_the_package_roots(files):
    parts = files / "src" / "parts"
    d = cablespan.load_urdf(files / "arm.urdf.xacro", packages={"parts_pkg": parts})
    assert arm_length(d.device) == pytest.approx(0.5)  # the argument's default
    d = cablespan.load_urdf(
        files / "arm.urdf.xacro", xacro_args={"length": "0.8"}, ros_package_path=str(files / "src")
    )
    assert arm_length(d.device) == pytest.approx(0.8)
    base = next(link for link in d.device.links if link.name == "base")
    assert float(np.ptp(base.vertices, axis=0).max()) == pytest.approx(0.2)

    argv = [
        "verify",
        "--robot",
        str(files / "robot.json"),
        "--device",
        str(files / "arm.urdf.xacro"),
    ]
    argv += ["--package", f"parts_pkg={parts}", "--xacro-arg", "length=0.8", "--json"]
    code, out, err = run(argv)
    assert code == 0, err
    assert err == ""  # xacro's warnings are not printed
    assert {r["link"] for r in json.loads(out)["results"]} == {"base", "arm"}


def test_a_failed_expansion_says_what_and_how_to_expand_by_hand(files):
    argv = [
        "verify",
        "--robot",
        str(files / "robot.json"),
        "--device",
        str(files / "arm.urdf.xacro"),
    ]
    code, out, err = run(argv)
    assert code == 2 and out == "" and "Traceback" not in err
    assert "package 'parts_pkg' not found: give --package parts_pkg=DIR" in err
    broken = files / "broken.xacro"
    broken.write_text(ARM.replace("${arm_length}", "${no_such_property}"))
    code, out, err = run(
        [*argv[:-1], str(broken), "--package", f"parts_pkg={files / 'src' / 'parts'}"]
    )
    assert code == 2 and "Traceback" not in err
    assert "xacro expansion failed" in err and "no_such_property" in err
    assert f"xacro {broken} > robot.urdf" in err
    (files / "plain.urdf").write_text("<robot name='r'/>")
    with pytest.raises(InputError, match=r"only applies to a \.xacro device") as info:
        cablespan.load_urdf(files / "plain.urdf", xacro_args={"length": "1"})
    assert info.value.field == "--xacro-arg"
    code, _, err = run([*argv, "--xacro-arg", "length"])
    assert code == 2 and "expected NAME=VALUE" in err


def test_the_remote_command_line_expands_before_it_uploads(files, live_server):
    parts = files / "src" / "parts"
    argv = [
        "verify",
        "--robot",
        str(files / "robot.json"),
        "--device",
        str(files / "arm.urdf.xacro"),
    ]
    argv += ["--package", f"parts_pkg={parts}", "--xacro-arg", "length=0.8", "--json"]
    code, out, err = run(argv)
    assert code == 0, err
    local = json.loads(out)["results"]
    code, out, err = run([*argv, "--server", live_server])
    assert code == 0, err
    remote = json.loads(out)["results"]
    assert [(r["cable"], r["link"], r["verdict"], r["lower_m"]) for r in remote] == [
        (r["cable"], r["link"], r["verdict"], r["lower_m"]) for r in local
    ]
