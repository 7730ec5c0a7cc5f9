"""CASPR import: the real CoGiRo files reproduce the shipped JSON; bad files are named."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.io.caspr import robot_from_caspr
from cablespan.geometry.model.robot import robot_from_dict
from scipy.spatial.transform import Rotation

DATA = Path(__file__).parent / "data" / "caspr"
CABLES = (DATA / "CoGiRo_cables.xml").read_text(encoding="utf-8")
BODIES = (DATA / "CoGiRo_bodies.xml").read_text(encoding="utf-8")
SHIPPED = json.loads(resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text())


def test_real_files_are_the_caspr_originals():
    # The stored copies keep CASPR's DOCTYPE lines and tab-indented cables 5 to 8.
    assert CABLES.startswith('<?xml version="1.0" encoding="utf-8"?>\n<!DOCTYPE cables SYSTEM')
    assert CABLES.count('\t<cable_ideal name="cable') == 4
    assert CABLES.count("<cable_ideal ") == 8
    assert 'type="SPATIAL_EULER_XYZ"' in BODIES


def test_cogiro_original_reproduces_shipped_json():
    robot = robot_from_caspr(CABLES, BODIES, cable_set="original")
    expected = robot_from_dict(SHIPPED)
    assert robot.name == "CoGiRo" == expected.name
    assert robot.names == expected.names == tuple(str(i) for i in range(1, 9))
    assert robot.euler.sequence == "XYZ"
    np.testing.assert_allclose(robot.base_anchors, expected.base_anchors, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        robot.platform_anchors, expected.platform_anchors, rtol=0, atol=1e-12
    )
    # Spot values straight from the XML text.
    np.testing.assert_array_equal(robot.base_anchors[0], [-7.1775, -5.4361, 5.3911])
    np.testing.assert_array_equal(robot.platform_anchors[6], [0.5021, 0.2750, -0.0007])
    assert robot.extra["com"] == [-0.034, -0.013, 0.264]
    assert robot.extra["initial_pose"] == [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(robot.radii, np.zeros(8))


def test_default_cable_set_and_radius_and_name():
    robot = robot_from_caspr(CABLES, BODIES, radius_m=0.002, name="mine")
    expected = robot_from_dict(SHIPPED)  # the JSON's cable_radius_assumed is 0.002
    assert robot.extra["cable_set"] == "original"
    assert robot.name == "mine"
    np.testing.assert_array_equal(robot.radii, expected.radii)
    np.testing.assert_array_equal(robot.base_anchors, expected.base_anchors)


def test_without_bodies_file():
    robot = robot_from_caspr(CABLES)
    expected = robot_from_dict(SHIPPED)
    assert robot.name == "robot"
    assert robot.euler.sequence == "XYZ"
    np.testing.assert_array_equal(robot.platform_anchors, expected.platform_anchors)
    np.testing.assert_array_equal(robot.base_anchors, expected.base_anchors)


def test_bytes_input_gives_the_same_robot():
    a = robot_from_caspr(CABLES.encode("utf-8"), BODIES.encode("utf-8"))
    b = robot_from_caspr(CABLES, BODIES)
    np.testing.assert_array_equal(a.base_anchors, b.base_anchors)
    assert a.names == b.names


def test_xyz_convention_matches_caspr_rotation():
    # CASPR's SphericalEulerXYZ: R = Rx(a) Ry(b) Rz(g), written out by hand.
    robot = robot_from_caspr(CABLES, BODIES)
    a, b, g = 0.3, -0.2, 0.5

    def rx(t):
        return np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])

    def ry(t):
        return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])

    def rz(t):
        return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])

    by_hand = rx(a) @ ry(b) @ rz(g)
    ours = robot.euler.matrices(np.array([[a, b, g]]))[0]
    np.testing.assert_allclose(ours, by_hand, atol=1e-15)
    np.testing.assert_allclose(Rotation.from_euler("XYZ", [a, b, g]).as_matrix(), by_hand)


def test_com_reference_adds_the_centre_of_mass():
    cables = CABLES.replace('attachment_reference="joint"', 'attachment_reference="com"', 1)
    robot = robot_from_caspr(cables, BODIES)
    np.testing.assert_allclose(
        robot.platform_anchors[0],
        np.array([0.5032, -0.4928, 0.0]) + np.array([-0.034, -0.013, 0.264]),
        rtol=0,
        atol=1e-15,
    )
    np.testing.assert_array_equal(robot.platform_anchors[1], [-0.5097, 0.3508, 0.9976])
    with pytest.raises(InputError) as err:
        robot_from_caspr(cables)
    assert (
        err.value.field == "/cables/cable_set[@id='original']/cable_ideal[1]/@attachment_reference"
    )
    assert "com_location" in err.value.message


def test_parent_location_moves_base_anchors_so_pose_is_caspr_q():
    bodies = BODIES.replace("<location>0.0 0.0 0.0</location>", "<location>1.0 -2.0 0.5</location>")
    robot = robot_from_caspr(CABLES, bodies)
    # CASPR: platform point at loc + q[:3] + R b; cable vector = that − a.
    q = np.array([0.4, -0.3, 2.1, 0.1, 0.2, -0.15])
    loc = np.array([1.0, -2.0, 0.5])
    r = Rotation.from_euler("XYZ", q[3:]).as_matrix()
    caspr_vectors = np.array(
        [
            loc + q[:3] + r @ b - a
            for a, b in zip(
                robot_from_dict(SHIPPED).base_anchors,
                robot_from_dict(SHIPPED).platform_anchors,
                strict=True,
            )
        ]
    )
    ours = q[:3] + robot.platform_anchors @ r.T - robot.base_anchors
    np.testing.assert_allclose(ours, caspr_vectors, rtol=0, atol=1e-12)


def _drop_platform_attachment_of_cable_3(text: str) -> str:
    block = (
        "        <attachment>\n          <link>1</link>\n"
        "          <location>-0.5032 -0.2700 0.0</location>\n        </attachment>\n"
    )
    assert block in text
    return text.replace(block, "")


BILLION_LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE cables [<!ENTITY a "aaaaaaaaaa">'
    '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><cables>&b;</cables>'
)


@pytest.mark.parametrize(
    ("cables", "bodies", "cable_set", "field", "message"),
    [
        (CABLES[:2000], None, None, "cables_xml", "unparseable XML"),
        ("not xml at all", None, None, "cables_xml", "unparseable XML"),
        (CABLES, BODIES[:-10], None, "bodies_xml", "unparseable XML"),
        (CABLES, None, "nope", "cable_set", "'nope'"),
        (BILLION_LAUGHS, None, None, "cables_xml", "entity 'a'"),
        (
            '<!DOCTYPE c SYSTEM "x.dtd"><cables><cable_set id="s">&ext;</cable_set></cables>',
            None,
            None,
            "cables_xml",
            "entity 'ext'",
        ),
        (BODIES, None, None, "cables_xml", "expected <cables>"),
        ("<cables/>", None, None, "/cables/cable_set", "no <cable_set>"),
        (
            _drop_platform_attachment_of_cable_3(CABLES),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[3]/attachments/attachment",
            "link 1",
        ),
        (
            CABLES.replace(
                "<location>-7.1775 -5.4361 5.3911</location>", "<location>1 2</location>"
            ),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[1]/attachments/attachment[1]/location",
            "expected 3 numbers",
        ),
        (
            CABLES.replace("-7.1775 -5.4361 5.3911", "-7.1775 nan 5.3911"),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[1]/attachments/attachment[1]/location",
            "not finite",
        ),
        (
            CABLES.replace("<link>1</link>", "<link>2</link>", 1),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[1]/attachments/attachment[2]/link",
            "expected 0 (base) or 1",
        ),
        (
            CABLES.replace('name="cable 2" ', "", 1),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[2]/@name",
            "is required",
        ),
        (
            CABLES.replace('name="cable 2"', 'name="cable 1"', 1),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[2]/@name",
            "duplicate cable name 'cable 1' (also cable 1)",
        ),
        (
            CABLES.replace('attachment_reference="joint"', 'attachment_reference="tip"', 1),
            None,
            None,
            "/cables/cable_set[@id='original']/cable_ideal[1]/@attachment_reference",
            "'tip'",
        ),
        (
            CABLES,
            BODIES.replace("SPATIAL_EULER_XYZ", "SPATIAL_QUATERNION"),
            None,
            "/bodies_system/links/link_rigid/joint/@type",
            "'SPATIAL_QUATERNION'",
        ),
        (
            CABLES,
            BODIES.replace("<parent>", "<parent_gone>").replace("</parent>", "</parent_gone>"),
            None,
            "/bodies_system/links/link_rigid/parent",
            "is required",
        ),
    ],
)
def test_bad_files_raise_input_error_naming_the_element(cables, bodies, cable_set, field, message):
    with pytest.raises(InputError) as err:
        robot_from_caspr(cables, bodies, cable_set=cable_set)
    assert err.value.field == field
    assert message in err.value.message


def test_three_attachments_are_refused():
    extra = (
        "<attachment>\n          <link>1</link>\n"
        "          <location>0 0 0</location>\n        </attachment>\n"
        "      </attachments>"
    )
    cables = CABLES.replace("</attachments>", extra, 1)
    with pytest.raises(InputError) as err:
        robot_from_caspr(cables)
    # The duplicate link is caught first, on the third attachment.
    assert err.value.field.endswith("cable_ideal[1]/attachments/attachment[3]/link")


def test_several_sets_pick_the_requested_one():
    second = CABLES.split('<cable_set id="original">')[1].split("</cable_set>")[0]
    second = second.replace("-7.1775 -5.4361 5.3911", "-7.0 -5.0 5.0")
    cables = CABLES.replace("</cables>", f'<cable_set id="moved">{second}</cable_set>\n</cables>')
    moved = robot_from_caspr(cables, cable_set="moved")
    original = robot_from_caspr(cables)  # default_cable_set="original"
    np.testing.assert_array_equal(moved.base_anchors[0], [-7.0, -5.0, 5.0])
    np.testing.assert_array_equal(original.base_anchors[0], [-7.1775, -5.4361, 5.3911])
    no_default = cables.replace(' default_cable_set="original"', "")
    with pytest.raises(InputError) as err:
        robot_from_caspr(no_default)
    assert err.value.field == "cable_set"
    assert "'original', 'moved'" in err.value.message


def test_names_without_a_common_cable_prefix_are_kept():
    cables = CABLES.replace('name="cable 1"', 'name="front-left"')
    robot = robot_from_caspr(cables)
    assert robot.names[0] == "front-left"
    assert robot.names[1] == "cable 2"


def test_bodies_q_range_becomes_the_robot_workspace_document():
    from importlib import resources

    from cablespan.geometry.model.workspace import workspace_from_dict

    root = resources.files("cablespan.geometry").joinpath(
        "data", "caspr"
    )  # shipped with the package
    cables = root.joinpath("CoGiRo_cables.xml").read_text("utf-8")
    bodies = root.joinpath("CoGiRo_bodies.xml").read_text("utf-8")
    robot = robot_from_caspr(cables, bodies)
    doc = robot.extra["workspace"]
    assert "q_min/q_max" in doc.pop("source")
    ws = workspace_from_dict(doc)
    # CoGiRo_bodies.xml: q_min="-7.0 -5.0 0.0 -3.1416 -3.1416 -3.1416", q_max the opposite.
    assert ws.position_min.tolist() == [-7.0, -5.0, 0.0]
    assert ws.position_max.tolist() == [7.0, 5.0, 5.0]
    assert ws.angle_max.tolist() == pytest.approx([3.1416] * 3)
    bad = bodies.replace('q_max="7.0 5.0 5.0', 'q_max="-8.0 5.0 5.0')
    with pytest.raises(InputError) as exc:
        robot_from_caspr(cables, bad)
    assert exc.value.field.endswith("joint/@q_min")


def test_q_range_workspace_is_the_same_rotations_as_caspr_per_scipy():
    """The workspace of the bodies' q_min/q_max, in the robot's Euler sequence, holds the
    same platform rotations as CASPR's q: scipy's intrinsic 'XYZ' (CASPR's
    SPATIAL_EULER_XYZ, R = Rx Ry Rz) at random q of the range equals the robot's Euler
    matrices at the corresponding point of the workspace box, and positions are q[0:3]."""
    import re

    from cablespan.geometry.model.workspace import workspace_from_dict

    robot = robot_from_caspr(CABLES, BODIES)
    ws = workspace_from_dict(robot.extra["workspace"])
    bounds = {
        key: np.array([float(v) for v in re.search(f'{key}="([^"]+)"', BODIES)[1].split()])
        for key in ("q_min", "q_max")
    }
    q_min, q_max = bounds["q_min"], bounds["q_max"]
    np.testing.assert_array_equal(ws.position_min, q_min[:3])
    np.testing.assert_array_equal(ws.position_max, q_max[:3])
    np.testing.assert_allclose(ws.angle_min, q_min[3:], rtol=0, atol=1e-15)
    np.testing.assert_allclose(ws.angle_max, q_max[3:], rtol=0, atol=1e-15)
    t = np.random.default_rng(9).uniform(size=(500, 6))
    q = q_min + t * (q_max - q_min)
    caspr = Rotation.from_euler("XYZ", q[:, 3:]).as_matrix()
    angles = ws.angle_min + t[:, 3:] * (ws.angle_max - ws.angle_min)
    np.testing.assert_allclose(robot.euler.matrices(angles), caspr, rtol=0, atol=1e-12)
    positions = ws.position_min + t[:, :3] * (ws.position_max - ws.position_min)
    np.testing.assert_allclose(positions, q[:, :3], rtol=0, atol=1e-12)
    source = robot.extra["workspace"]["source"]
    assert (
        source
        == "CASPR bodies q_min/q_max (joint SPATIAL_EULER_XYZ: the robot's 'XYZ' Euler angles)"
    )
