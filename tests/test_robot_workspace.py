"""Robot and workspace parsing: values, units, and errors that name the exact field."""

from __future__ import annotations

import copy
import json
from importlib import resources

import numpy as np
import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.model.euler import EulerConvention
from cablespan.geometry.model.robot import Robot, robot_from_dict
from cablespan.geometry.model.workspace import Workspace, workspace_from_dict

COGIRO = json.loads(resources.files("cablespan.geometry").joinpath("data/cogiro.json").read_text())


def small_robot() -> dict:
    return {
        "name": "tri",
        "euler": "zyx",
        "cables": [
            {"name": "a", "base_anchor": [1, 2, 3], "platform_anchor": [0.1, 0, 0]},
            {"name": "b", "base_anchor": [-1, 2, 3], "platform_anchor": [0, 0.1, 0]},
            {"name": "c", "base_anchor": [0, -2, 3], "platform_anchor": [0, 0, 0.1]},
            {"name": "d", "base_anchor": [0, 0, 4], "platform_anchor": [0, 0, 0], "radius": 0.01},
        ],
    }


def small_workspace() -> dict:
    return {
        "position": {"min": [-1, -1, 1], "max": [1, 1, 3]},
        "orientation": {"min": [-10, -20, -30], "max": [10, 20, 30]},
    }


# --- values -----------------------------------------------------------------------


def test_cogiro_parses_to_the_shipped_numbers():
    robot = robot_from_dict(COGIRO)
    assert robot.name == "CoGiRo"
    assert robot.euler == EulerConvention("XYZ")
    assert robot.names == tuple(str(i) for i in range(1, 9))
    assert robot.base_anchors.shape == (8, 3) and robot.base_anchors.dtype == np.float64
    np.testing.assert_array_equal(robot.base_anchors[0], [-7.1775, -5.4361, 5.3911])
    np.testing.assert_array_equal(robot.platform_anchors[6], [0.5021, 0.275, -0.0007])
    # No per-cable radius: the file's cable_radius_assumed applies.
    np.testing.assert_array_equal(robot.radii, np.full(8, 0.002))


def test_cogiro_default_workspace_in_radians():
    ws = workspace_from_dict(COGIRO["default_workspace"])
    np.testing.assert_array_equal(ws.position_min, [-2.0, -1.5, 1.0])
    np.testing.assert_array_equal(ws.position_max, [2.0, 1.5, 3.0])
    np.testing.assert_allclose(ws.angle_min, np.full(3, -np.pi / 9), rtol=1e-15)
    np.testing.assert_allclose(ws.angle_max, np.full(3, np.pi / 9), rtol=1e-15)
    np.testing.assert_allclose(ws.angle_halfwidth, np.full(3, np.pi / 9), rtol=1e-15)
    np.testing.assert_array_equal(ws.angle_center, np.zeros(3))
    assert ws.position_corners.shape == (8, 3)
    assert {tuple(c) for c in ws.position_corners} == {
        (x, y, z) for x in (-2.0, 2.0) for y in (-1.5, 1.5) for z in (1.0, 3.0)
    }


def test_round_trips():
    robot = robot_from_dict(small_robot())
    again = robot_from_dict(robot.to_dict())
    assert again.names == robot.names and again.euler.sequence == "zyx"
    np.testing.assert_array_equal(again.base_anchors, robot.base_anchors)
    np.testing.assert_array_equal(again.platform_anchors, robot.platform_anchors)
    np.testing.assert_array_equal(again.radii, [0.0, 0.0, 0.0, 0.01])
    ws = workspace_from_dict(small_workspace())
    back = ws.to_dict()
    np.testing.assert_allclose(back["orientation"]["min"], [-10, -20, -30], rtol=1e-14)
    np.testing.assert_allclose(back["orientation"]["max"], [10, 20, 30], rtol=1e-14)
    assert back["position"] == small_workspace()["position"]


@pytest.mark.parametrize(
    ("zero_axes", "n_corners"), [((), 8), ((0,), 4), ((1, 2), 2), ((0, 1, 2), 1)]
)
def test_zero_width_ranges_are_allowed(zero_axes, n_corners):
    data = small_workspace()
    for k in zero_axes:
        data["position"]["max"][k] = data["position"]["min"][k]
        data["orientation"]["max"][k] = data["orientation"]["min"][k]
    ws = workspace_from_dict(data)
    assert ws.position_corners.shape == (n_corners, 3)
    for k in zero_axes:
        assert ws.angle_halfwidth[k] == 0.0
        assert ws.angle_min[k] == ws.angle_max[k] == np.deg2rad(data["orientation"]["min"][k])


def test_integer_names_and_numbers_are_accepted():
    data = small_robot()
    data["cables"][0]["name"] = 7
    data["cables"][0]["base_anchor"] = [1, 2, 3]
    robot = robot_from_dict(data)
    assert robot.names[0] == "7"
    np.testing.assert_array_equal(robot.base_anchors[0], [1.0, 2.0, 3.0])


# --- robot errors -------------------------------------------------------------------


def _robot_error(mutate) -> InputError:
    data = small_robot()
    mutate(data)
    with pytest.raises(InputError) as exc:
        robot_from_dict(data)
    return exc.value


def _set(path, value):
    def mutate(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return mutate


def _delete(path):
    def mutate(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return mutate


ROBOT_ERRORS = [
    # (mutation, field, words the message must contain)
    (_set(["euler"], "XYY"), "robot.euler", ["'XYY'"]),
    (_set(["euler"], "xYz"), "robot.euler", ["'xYz'"]),
    (_set(["euler"], 123), "robot.euler", ["123"]),
    (_set(["units"], "mm"), "robot.units", ["'mm'"]),
    (_delete(["cables"]), "robot.cables", ["required"]),
    (_set(["cables"], []), "robot.cables", ["at least one"]),
    (_set(["cables"], {"a": 1}), "robot.cables", ["list"]),
    (_set(["cables", 2], [1, 2, 3]), "robot.cables[2]", ["object"]),
    (_delete(["cables", 1, "name"]), "robot.cables[1].name", ["required"]),
    (_set(["cables", 1, "name"], ""), "robot.cables[1].name", ["non-empty"]),
    (_set(["cables", 1, "name"], True), "robot.cables[1].name", ["True"]),
    (_set(["cables", 3, "name"], "b"), "robot.cables[3].name", ["duplicate", "'b'", "[1]"]),
    (_delete(["cables", 0, "base_anchor"]), "robot.cables[0].base_anchor", ["required"]),
    (_set(["cables", 0, "base_anchor"], [1, 2]), "robot.cables[0].base_anchor", ["3 numbers"]),
    (_set(["cables", 0, "base_anchor"], [1, 2, 3, 4]), "robot.cables[0].base_anchor", ["3"]),
    (_set(["cables", 0, "base_anchor"], "1 2 3"), "robot.cables[0].base_anchor", ["3"]),
    (_set(["cables", 2, "base_anchor"], [1, float("nan"), 3]), "robot.cables[2].base_anchor[1]",
     ["nan", "finite"]),
    (_set(["cables", 2, "platform_anchor"], [0, 0, float("inf")]),
     "robot.cables[2].platform_anchor[2]", ["inf", "finite"]),
    (_set(["cables", 2, "platform_anchor"], [0, 0, -float("inf")]),
     "robot.cables[2].platform_anchor[2]", ["inf"]),
    (_set(["cables", 1, "platform_anchor"], [[0], [0], [0]]),
     "robot.cables[1].platform_anchor[0]", ["number"]),
    (_set(["cables", 1, "platform_anchor"], ["0", 0, 0]),
     "robot.cables[1].platform_anchor[0]", ["number"]),
    (_set(["cables", 1, "platform_anchor"], [0, False, 0]),
     "robot.cables[1].platform_anchor[1]", ["number"]),
    (_set(["cables", 0, "base_anchor"], [1, 2, 10**400]), "robot.cables[0].base_anchor[2]",
     ["finite"]),
    (_set(["cables", 3, "radius"], -0.1), "robot.cables[3].radius", [">= 0"]),
    (_set(["cables", 3, "radius"], float("nan")), "robot.cables[3].radius", ["finite"]),
    (_set(["cable_radius_assumed"], float("inf")), "robot.cable_radius_assumed", ["finite"]),
]  # fmt: skip


@pytest.mark.parametrize(("mutate", "field", "words"), ROBOT_ERRORS)
def test_robot_errors_name_the_field(mutate, field, words):
    err = _robot_error(mutate)
    assert err.field == field
    for w in words:
        assert w in err.message, (w, err.message)
    assert str(err).startswith(field + ": ")


def test_robot_not_an_object_and_custom_prefix():
    with pytest.raises(InputError) as exc:
        robot_from_dict([1, 2, 3])
    assert exc.value.field == "robot"
    data = small_robot()
    data["cables"][1]["base_anchor"] = [0, float("nan"), 0]
    with pytest.raises(InputError) as exc:
        robot_from_dict(data, field_prefix="body.robot")
    assert exc.value.field == "body.robot.cables[1].base_anchor[1]"


def test_robot_dataclass_checks():
    good = robot_from_dict(small_robot())
    kwargs = {
        "name": "r",
        "euler": EulerConvention("XYZ"),
        "names": good.names,
        "base_anchors": good.base_anchors,
        "platform_anchors": good.platform_anchors,
        "radii": good.radii,
    }
    assert isinstance(Robot(**kwargs), Robot)
    cases = [
        ({"names": ()}, "robot.cables"),
        ({"names": ("a", "b", "c", "a")}, "robot.cables[3].name"),
        ({"base_anchors": good.base_anchors[:3]}, "robot.cables[].base_anchor"),
        ({"platform_anchors": good.platform_anchors[:, :2]}, "robot.cables[].platform_anchor"),
        ({"radii": np.array([0.0, -1.0, 0.0, 0.0])}, "robot.cables[1].radius"),
    ]
    bad_plat = good.platform_anchors.copy()
    bad_plat[2, 1] = np.nan
    cases.append(({"platform_anchors": bad_plat}, "robot.cables[].platform_anchor"))
    for change, field in cases:
        with pytest.raises(InputError) as exc:
            Robot(**{**kwargs, **change})
        if field is not None:
            assert exc.value.field == field


# --- workspace errors --------------------------------------------------------------


def _ws_error(path, value, delete=False) -> InputError:
    data = copy.deepcopy(small_workspace())
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    with pytest.raises(InputError) as exc:
        workspace_from_dict(data)
    return exc.value


WS_ERRORS = [
    (["position", "min", 2], 3.5, "workspace.position.min[2]",
     ["3.5", "above", "workspace.position.max[2] = 3"]),
    (["orientation", "min", 1], 25, "workspace.orientation.min[1]", ["25", "above", "20"]),
    (["position", "max", 0], float("nan"), "workspace.position.max[0]", ["nan", "finite"]),
    (["orientation", "max", 2], float("inf"), "workspace.orientation.max[2]", ["finite"]),
    (["orientation", "min", 0], -float("inf"), "workspace.orientation.min[0]", ["finite"]),
    (["position", "min"], [0, 0], "workspace.position.min", ["3 numbers"]),
    (["position", "max"], [[1, 1, 3]], "workspace.position.max", ["3 numbers"]),
    (["orientation", "max"], 20, "workspace.orientation.max", ["3 numbers"]),
    (["orientation", "max", 1], "20", "workspace.orientation.max[1]", ["number"]),
    (["position"], [1, 2, 3], "workspace.position", ["object"]),
]  # fmt: skip


@pytest.mark.parametrize(("path", "value", "field", "words"), WS_ERRORS)
def test_workspace_errors_name_the_field(path, value, field, words):
    err = _ws_error(path, value)
    assert err.field == field
    for w in words:
        assert w in err.message, (w, err.message)


@pytest.mark.parametrize(
    ("path", "field"),
    [
        (["position"], "workspace.position"),
        (["orientation"], "workspace.orientation"),
        (["position", "min"], "workspace.position.min"),
        (["orientation", "max"], "workspace.orientation.max"),
    ],
)
def test_workspace_missing_fields(path, field):
    err = _ws_error(path, None, delete=True)
    assert err.field == field
    assert "required" in err.message


def test_workspace_not_an_object_and_dataclass_checks():
    with pytest.raises(InputError) as exc:
        workspace_from_dict("box")
    assert exc.value.field == "workspace"
    z = np.zeros(3)
    with pytest.raises(InputError) as exc:
        Workspace(z, np.array([1.0, -1.0, 1.0]), z, z)
    assert exc.value.field == "workspace.position.min[1]"
    with pytest.raises(InputError) as exc:
        Workspace(z, z, np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, 0.1]))
    assert exc.value.field == "workspace.orientation.min[2]"
    with pytest.raises(InputError) as exc:
        Workspace(z, z, np.zeros(2), z)
    assert exc.value.field == "workspace.orientation.min"
    with pytest.raises(InputError) as exc:
        Workspace(z, np.array([1.0, np.inf, 1.0]), z, z)
    assert exc.value.field == "workspace.position.max"
