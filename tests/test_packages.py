"""Package roots: ``package://NAME/...`` read through ``--package NAME=DIR``, the URDF's
own package, ``ROS_PACKAGE_PATH`` and ``--mesh-dir``; never outside a root; an unknown
package named in a clear error (exit 2, HTTP 422); the same meshes uploaded over HTTP
keyed by their package:// URL; the Python API ``cablespan.load_urdf``.

Real packages: example-robot-data's UR5 (STL collision meshes) and Panda (7 joints).
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.packages import PackageRoots, crawl, parse_package_option
from cablespan.service.cli import main
from support.robot_packages import MOUNT, PACKAGE, PANDA, SHARE, UR5

import cablespan

BOX = "package://demo_pkg/meshes/box.stl"
URDF = f"""<robot name="one">
  <link name="base"><collision><geometry><mesh filename="{BOX}"/></geometry></collision></link>
  <link name="arm"><collision><origin xyz="0 0 0.5"/>
    <geometry><mesh filename="package://other_pkg/part.stl"/></geometry></collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="1"/></joint>
</robot>
"""


# A small 4-cable robot with its own workspace: quick spans.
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


def box_stl(size: float) -> bytes:
    return trimesh.creation.box(extents=[size] * 3).export(file_type="stl")


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """demo_pkg (with package.xml, the URDF inside) and other_pkg (a bare folder) under
    one ROS_PACKAGE_PATH root; a secret file beside them."""
    demo = tmp_path / "ws" / "src" / "demo_pkg"
    (demo / "meshes").mkdir(parents=True)
    (demo / "urdf").mkdir()
    (demo / "package.xml").write_text("<package><name>demo_pkg</name></package>")
    (demo / "meshes" / "box.stl").write_bytes(box_stl(0.1))
    (demo / "urdf" / "one.urdf").write_text(URDF)
    other = tmp_path / "ws" / "src" / "other"
    other.mkdir()
    (other / "package.xml").write_text("<package><name>other_pkg</name></package>")
    (other / "part.stl").write_bytes(box_stl(0.2))
    (tmp_path / "secret.stl").write_bytes(box_stl(5.0))
    return tmp_path


def extents(device) -> dict[str, float]:
    return {link.name: float(np.ptp(link.vertices, axis=0).max()) for link in device.links}


def test_crawl_names_packages_by_their_manifest(tree):
    found = crawl(f"{tree / 'nowhere'}:{tree / 'ws'}")
    assert found == {
        "demo_pkg": (tree / "ws" / "src" / "demo_pkg").resolve(),
        "other_pkg": (tree / "ws" / "src" / "other").resolve(),
        "other": (tree / "ws" / "src" / "other").resolve(),  # by its folder too
    }
    assert parse_package_option("a=/x") == ("a", Path("/x"))
    for bad in ("a", "=/x", "a=", "a/b=/x"):
        with pytest.raises(InputError) as info:
            parse_package_option(bad)
        assert info.value.field == "--package"


def test_packages_resolve_in_order_explicit_own_ros_path(tree, monkeypatch):
    urdf = tree / "ws" / "src" / "demo_pkg" / "urdf" / "one.urdf"
    # The command line reads ROS_PACKAGE_PATH from the environment:
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tree / "ws"))
    (tree / "robot.json").write_text(json.dumps(ROBOT))
    report = run_json(["verify", "--robot", str(tree / "robot.json"), "--device", str(urdf),
                       "--mount", "0", "0", "-1", "0", "0", "0", "--json"])  # fmt: skip
    assert {r["link"] for r in report["results"]} == {"base", "arm"}
    monkeypatch.delenv("ROS_PACKAGE_PATH")
    # The URDF's own package (package.xml two levels up) and ROS_PACKAGE_PATH:
    d = cablespan.load_urdf(urdf, ros_package_path=str(tree / "ws")).device
    assert extents(d) == pytest.approx({"base": 0.1, "arm": 0.2})
    # --package wins over both:
    alt = tree / "alt"
    alt.mkdir()
    (alt / "part.stl").write_bytes(box_stl(0.3))
    d = cablespan.load_urdf(
        urdf, packages={"other_pkg": alt}, ros_package_path=str(tree / "ws")
    ).device
    assert extents(d) == pytest.approx({"base": 0.1, "arm": 0.3})


def test_an_unknown_package_is_named_with_the_option_to_give(tree, capsys):
    urdf = tree / "ws" / "src" / "demo_pkg" / "urdf" / "one.urdf"
    with pytest.raises(
        InputError, match="package 'other_pkg' not found: give --package other_pkg=DIR"
    ):
        cablespan.load_urdf(urdf, ros_package_path="")
    code = main(["verify", "--device", str(urdf)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert "package 'other_pkg' not found: give --package other_pkg=DIR" in err
    assert "Traceback" not in err
    code = main(["verify", "--device", str(urdf), "--package", "other_pkg"])
    assert code == 2 and "expected NAME=DIR" in capsys.readouterr().err
    code = main(["verify", "--device", str(urdf), "--package", f"other_pkg={tree / 'none'}"])
    assert code == 2 and "is not a directory" in capsys.readouterr().err
    code = main(["verify", "--package", f"other_pkg={tree}"])  # the stabilizer: no URDF
    assert code == 2 and "--package: only applies to a URDF" in capsys.readouterr().err


def test_nothing_is_read_outside_a_root(tree):
    """``..`` past the root, a symbolic link out of it, an absolute path, a URL."""
    demo = tree / "ws" / "src" / "demo_pkg"
    roots = PackageRoots.of({"demo_pkg": demo}, None, demo / "urdf" / "one.urdf")
    for ref in (
        "package://demo_pkg/../../../secret.stl",
        "package://demo_pkg/meshes/../../../../secret.stl",
        "/etc/passwd",
        "file:///etc/passwd",
        "http://example.com/a.stl",
    ):
        text = URDF.replace(BOX, ref)
        (demo / "urdf" / "bad.urdf").write_text(text)
        with pytest.raises(InputError) as info:
            cablespan.load_urdf(demo / "urdf" / "bad.urdf", packages={"demo_pkg": demo})
        assert "mesh/@filename" in info.value.field, ref
    (demo / "meshes" / "link.stl").symlink_to(tree / "secret.stl")
    with pytest.raises(InputError, match="leaves its package root"):
        roots.read({"file": "meshes/link.stl", "package": "demo_pkg"}, "mesh")
    np.testing.assert_equal(
        roots.read({"file": "meshes/box.stl", "package": "demo_pkg"}, "mesh"), box_stl(0.1)
    )


def test_http_names_the_missing_mesh_by_its_package_url(tree):
    from cablespan.service.http.app import create_app
    from cablespan.service.settings import Settings
    from fastapi.testclient import TestClient

    client = TestClient(create_app(Settings(auth="off")))
    urdf = (tree / "ws" / "src" / "demo_pkg" / "urdf" / "one.urdf").read_bytes()
    files = {
        "urdf": ("one.urdf", urdf),
        "m0": (BOX, box_stl(0.1)),  # keyed by the package:// URL
    }
    request = {"robot": ROBOT, "workspace": ROBOT["default_workspace"]}
    response = client.post("/v1/verify", data={"request": json.dumps(request)}, files=files)
    assert response.status_code == 422
    assert "package://other_pkg/part.stl" in response.json()["detail"]
    files["m1"] = ("other_pkg/part.stl", box_stl(0.2))  # keyed by the package-relative path
    response = client.post("/v1/verify", data={"request": json.dumps(request)}, files=files)
    assert response.status_code == 200, response.text
    assert {r["link"] for r in response.json()["results"]} == {"base", "arm"}
    with pytest.raises(InputError, match="mesh_dir="):
        cablespan.load_urdf(tree / "ws" / "src" / "demo_pkg" / "urdf" / "one.urdf", tree)


def test_mesh_dir_still_stands_for_every_package(tree):
    """Without package roots, ``--mesh-dir`` (default the URDF's directory) is the root
    of every ``package://`` reference, as before."""
    flat = tree / "flat"
    (flat / "meshes").mkdir(parents=True)
    shutil.copy(tree / "ws" / "src" / "demo_pkg" / "meshes" / "box.stl", flat / "meshes")
    (flat / "part.stl").write_bytes(box_stl(0.2))
    (flat / "one.urdf").write_text(URDF)
    d = cablespan.load_urdf(flat / "one.urdf", ros_package_path="").device
    assert extents(d) == pytest.approx({"base": 0.1, "arm": 0.2})
    (tree / "elsewhere").mkdir()
    shutil.move(flat / "one.urdf", tree / "elsewhere" / "one.urdf")
    d = cablespan.load_urdf(tree / "elsewhere" / "one.urdf", mesh_dir=flat).device
    assert extents(d) == pytest.approx({"base": 0.1, "arm": 0.2})


def run_json(argv: list[str]) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    return json.loads(out.getvalue())


def test_ur5_and_panda_load_through_package():
    ur5 = cablespan.load_urdf(UR5, packages={PACKAGE: SHARE}, mount=MOUNT, ros_package_path="")
    names = [j.name for j in ur5.device.joints if j.kind != "fixed"]
    assert names == [
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
        "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
    ]  # fmt: skip
    # The UR5's upper arm is 0.425 m long (its DH parameter a2), read from the STL.
    upper = next(link for link in ur5.device.links if link.name == "upper_arm_link")
    assert 0.42 < np.ptp(upper.vertices, axis=0).max() < 0.6
    panda = cablespan.load_urdf(PANDA, packages={PACKAGE: SHARE}, ros_package_path="")
    moving = [j for j in panda.device.joints if j.kind != "fixed" and j.mimic is None]
    assert len(moving) >= 7
    # Read from inside example-robot-data (its package.xml above the URDF), no option:
    own = cablespan.load_urdf(UR5, mount=MOUNT, ros_package_path="")
    for a, b in zip(own.device.links, ur5.device.links, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)


def test_ros_package_path_finds_a_package_by_its_folder(monkeypatch, tmp_path):
    """example-robot-data's package.xml names it example_robot_descriptions, its URDFs
    example-robot-data: a ROS_PACKAGE_PATH package is found by both."""
    found = crawl(str(SHARE.parent))
    assert found[PACKAGE] == found["example_robot_descriptions"] == SHARE.resolve()
    copy = tmp_path / "ur5_robot.urdf"  # outside the package: found on the path only
    shutil.copy(UR5, copy)
    with pytest.raises(InputError, match=f"package '{PACKAGE}' not found"):
        cablespan.load_urdf(copy, ros_package_path="")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(SHARE.parent))
    d = cablespan.load_urdf(copy, mount=MOUNT)
    assert len(d.device.links) >= 6


def test_http_upload_keyed_by_package_url_and_remote_cli_equal_local(tree, live_server):
    """The remote command line uploads the URDF with its meshes keyed by their
    package:// URL; the service resolves them by that key (two packages' files may
    share a file name) and answers as the local run does."""
    urdf = tree / "ws" / "src" / "demo_pkg" / "urdf" / "one.urdf"
    other = tree / "ws" / "src" / "other"
    (other / "box.stl").write_bytes(box_stl(0.2))  # the same file name in two packages
    (tree / "ws" / "src" / "demo_pkg" / "one2.urdf").write_text(
        URDF.replace("package://other_pkg/part.stl", "package://other_pkg/box.stl")
    )
    urdf = tree / "ws" / "src" / "demo_pkg" / "one2.urdf"
    (tree / "robot.json").write_text(json.dumps(ROBOT))
    argv = ["verify", "--robot", str(tree / "robot.json"), "--device", str(urdf), "--json"]
    argv += ["--package", f"other_pkg={other}"]
    argv += ["--mount", "-0.2", "-0.15", "0.1", "0", "0", "0", "--mode", "exact"]
    local = run_json(argv)
    remote = run_json([*argv, "--server", live_server])
    key = [(r["cable"], r["link"], r["verdict"], r["lower_m"]) for r in local["results"]]
    assert [(r["cable"], r["link"], r["verdict"], r["lower_m"]) for r in remote["results"]] == key

    from cablespan.service.documents import urdf_upload_resolver

    uploads = {"a": box_stl(0.1), "b": box_stl(0.2)}
    names = {"a": "package://demo_pkg/meshes/box.stl", "b": "other_pkg/box.stl"}
    resolve = urdf_upload_resolver(uploads, names)
    spec = {"file": "box.stl", "package": "other_pkg", "url": "package://other_pkg/box.stl"}
    assert resolve(spec, "m") == uploads["b"]
    spec = {"file": "meshes/box.stl", "package": "demo_pkg", "url": BOX}
    assert resolve(spec, "m") == uploads["a"]
    with pytest.raises(InputError, match=r"2 uploaded files are named 'box\.stl'"):
        resolve({"file": "x/box.stl", "package": "third", "url": "package://third/x/box.stl"}, "m")
