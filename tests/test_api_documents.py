"""OWASP API4 on the documents (issue 21): every string and list of a document has a
cap, names refuse control and bidirectional characters, every document refuses
unknown keys and type confusion; over HTTP (the in-process app) and in the parsers
that the command line shares."""

from __future__ import annotations

import copy
import json
import re
import warnings
from pathlib import Path

import pytest
from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import default
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings
from support.edge_cases import SMALL_ROBOT, SMALL_WORKSPACE, device

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

REPO = Path(__file__).resolve().parent.parent
ROBOT = {**SMALL_ROBOT, "default_workspace": SMALL_WORKSPACE}
MAX_NAME = default("max_name_chars")
MAX_TEXT = default("max_text_chars")
MAX_LIST = default("max_list_items")
# A trajectory of two waypoints inside the small robot's workspace.
PATH = {
    "interpolation": {"position": "linear", "orientation": "slerp"},
    "waypoints": [
        {"time_s": 0, "position": [0.0, 0.0, 1.1], "angles_deg": [0, 0, 0]},
        {"time_s": 1, "position": [0.1, 0.0, 1.1], "angles_deg": [0, 0, 5]},
    ],
}


@pytest.fixture(scope="module")
def client(tmp_path_factory) -> TestClient:
    data_dir = tmp_path_factory.mktemp("api-documents")
    return TestClient(create_app(Settings(auth="off", data_dir=data_dir, workers=1)))


def refused_at(response, loc: list) -> str:
    """The message of the 422's error at `loc` (the response must be that 422)."""
    assert response.status_code == 422, response.text[:500]
    errors = response.json()["errors"]
    matches = [e["msg"] for e in errors if e["loc"] == loc]
    assert matches, errors
    return matches[0]


def _set(document: dict, path: list, value) -> dict:
    changed = copy.deepcopy(document)
    target = changed
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return changed


def test_a_one_megabyte_device_name_is_refused_naming_the_field(client):
    response = client.post("/v1/devices", json={**device(), "name": "x" * 1_000_000})
    message = refused_at(response, ["body", "name"])
    assert message == f"has 1000000 characters; at most {MAX_NAME} allowed"
    assert len(response.content) < 10_000  # the value is not echoed back


def test_names_at_the_cap_are_stored_and_one_more_character_is_refused(client):
    at_cap = client.post("/v1/devices", json={**device(), "name": "n" * MAX_NAME})
    assert at_cap.status_code == 201, at_cap.text[:300]
    assert at_cap.json()["name"] == "n" * MAX_NAME
    over = client.post("/v1/robots", json={**ROBOT, "name": "n" * (MAX_NAME + 1)})
    assert "at most 256 allowed" in refused_at(over, ["body", "name"])


# (route, document, path of the name inside it) for every name of a stored document.
NAMES = [
    ("/v1/robots", ROBOT, ["name"]),
    ("/v1/robots", ROBOT, ["cables", 1, "name"]),
    ("/v1/devices", device(), ["name"]),
    ("/v1/devices", device(), ["links", 0, "name"]),
    ("/v1/devices", device(), ["joints", 0, "name"]),
    ("/v1/devices", device(), ["joints", 0, "child"]),
]
BAD_CHARACTERS = [
    ("\x00", "control character U+0000"),
    ("\x1b", "control character U+001B"),
    ("\x85", "control character U+0085"),
    ("\u202e", "bidirectional control U+202E"),
    ("\u202a", "bidirectional control U+202A"),
    ("\u2066", "bidirectional control U+2066"),
    ("\u2069", "bidirectional control U+2069"),
]


@pytest.mark.parametrize(("route", "document", "path"), NAMES, ids=lambda v: str(v))
@pytest.mark.parametrize(("char", "words"), BAD_CHARACTERS, ids=lambda v: repr(v))
def test_control_and_bidirectional_characters_in_names_are_refused(
    client, route, document, path, char, words
):
    response = client.post(route, json=_set(document, path, f"ab{char}cd"))
    assert refused_at(response, ["body", *path]) == f"contains the {words} at position 2"


def test_the_same_names_pass_the_command_lines_parsers_refused_the_same_way():
    with pytest.raises(InputError, match=r"robot\.cables\[0\]\.name.*U\+202E") as caught:
        robot_from_dict(_set(ROBOT, ["cables", 0, "name"], "a\u202eb"))
    assert caught.value.field == "robot.cables[0].name"
    with pytest.raises(InputError, match="U\\+0000") as caught:
        robot_from_dict(_set(ROBOT, ["name"], "a\x00"))
    assert caught.value.field == "robot.name"


def test_free_text_keeps_line_breaks_and_refuses_bidirectional_controls(client):
    ok = client.post("/v1/robots", json={**ROBOT, "description": "two\nlines\tand a tab"})
    assert ok.status_code == 201, ok.text[:300]
    stored = client.get(ok.headers["location"]).json()
    assert stored["document"]["description"] == "two\nlines\tand a tab"
    bidi = client.post("/v1/robots", json={**ROBOT, "description": "x\u202ey"})
    assert "U+202E" in refused_at(bidi, ["body", "description"])
    long = client.post("/v1/devices", json={**device(), "description": "d" * (MAX_TEXT + 1)})
    assert f"at most {MAX_TEXT} allowed" in refused_at(long, ["body", "description"])


@pytest.mark.parametrize(
    "path",
    [
        ["evil"],
        ["cables", 0, "evil"],
        ["default_workspace", "evil"],
        ["default_workspace", "position", "evil"],
        ["platform", "evil"],
    ],
    ids=lambda p: ".".join(map(str, p)),
)
def test_unknown_keys_of_a_robot_document_are_refused(client, path):
    document = copy.deepcopy(ROBOT)
    if path[0] == "platform":
        document["platform"] = {"note": "a note"}
    response = client.post("/v1/robots", json=_set(document, path, True))
    assert refused_at(response, ["body", *path]) == "is not a known key here"
    inline = client.post(
        "/v1/spans", json={"robot": _set(document, path, True), "method": "sampled", "samples": 2}
    )
    assert refused_at(inline, ["body", "robot", *path]) == "is not a known key here"


def test_the_parsers_refuse_unknown_robot_and_workspace_keys_too():
    with pytest.raises(InputError, match="is not a known key here") as caught:
        robot_from_dict({**ROBOT, "evil": True})
    assert caught.value.field == "robot.evil"
    with pytest.raises(InputError, match="is not a known key here") as caught:
        workspace_from_dict(_set(SMALL_WORKSPACE, ["orientation", "mid"], [0, 0, 0]))
    assert caught.value.field == "workspace.orientation.mid"


def test_the_shipped_cogiro_file_with_its_notes_is_still_a_valid_robot(client):
    cogiro = json.loads((REPO / "geometry" / "data" / "cogiro.json").read_text())
    assert {"euler_note", "platform"} <= set(cogiro) and "note" in cogiro["default_workspace"]
    response = client.post("/v1/robots", json=cogiro)
    assert response.status_code == 201, response.text[:300]
    assert response.json()["cables"] == 8


@pytest.mark.parametrize(
    ("route", "document", "path"),
    [
        ("/v1/robots", ROBOT, ["name"]),
        ("/v1/robots", ROBOT, ["description"]),
        ("/v1/devices", device(), ["name"]),
        ("/v1/devices", device(), ["links", 0, "name"]),
    ],
    ids=lambda v: str(v),
)
def test_a_list_is_never_turned_into_a_string(client, route, document, path):
    response = client.post(route, json=_set(document, path, ["x"]))
    assert refused_at(response, ["body", *path]) == "expected a string, got ['x']"
    assert robot_from_dict(ROBOT).name == "tiny"
    with pytest.raises(InputError, match=r"expected a string, got \['x'\]"):
        robot_from_dict(_set(ROBOT, ["name"], ["x"]))


def test_lists_without_a_cap_of_their_own_have_the_common_cap(client):
    shape = {"box": [0.1, 0.1, 0.1]}
    link = {"name": "tip", "meshes": [shape] * (MAX_LIST + 1)}
    response = client.post("/v1/devices", json={**device(), "links": [link]})
    message = refused_at(response, ["body", "links", 0, "meshes"])
    assert message == f"has {MAX_LIST + 1} items; at most {MAX_LIST} allowed"
    body = {"devices": [device()], "admissible_links": ["tip"] * (MAX_LIST + 1)}
    verify = client.post("/v1/verify", json=body)
    assert "at most" in refused_at(verify, ["body", "admissible_links"])


def test_the_published_schema_states_every_cap(client):
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    link_name = schemas["Link"]["properties"]["name"]
    assert link_name["maxLength"] == MAX_NAME and link_name["minLength"] == 1
    pattern = re.compile(link_name["pattern"])
    assert pattern.match("tip") and not pattern.match("t\u202eip") and not pattern.match("t\x00")
    assert schemas["DeviceDocument"]["properties"]["description"]["maxLength"] == MAX_TEXT
    assert schemas["Link"]["properties"]["meshes"]["maxItems"] == MAX_LIST
    assert schemas["RobotDocument"]["additionalProperties"] is False
    assert schemas["Cable"]["additionalProperties"] is False
    assert schemas["Workspace"]["additionalProperties"] is False
    assert schemas["Range3"]["additionalProperties"] is False


# ----------------------------------------------------------------- every field validated

CASPR = REPO / "tests" / "data" / "caspr"


def test_an_empty_request_part_is_the_empty_object_as_an_empty_body(client):
    files = {
        "request": (None, ""),
        "cables": ("c.xml", (CASPR / "CoGiRo_cables.xml").read_bytes(), "application/xml"),
        "bodies": ("b.xml", (CASPR / "CoGiRo_bodies.xml").read_bytes(), "application/xml"),
    }
    empty = client.post("/v1/spans", files=files)
    assert empty.status_code == 200, empty.text[:300]
    braces = client.post("/v1/spans", files={**files, "request": (None, "{}")})
    assert braces.status_code == 200
    assert empty.json()["spans"] == braces.json()["spans"]
    blank = client.post("/v1/spans", files={**files, "request": (None, " ")})
    assert "invalid JSON" in refused_at(blank, ["body", "request"])


@pytest.mark.parametrize(
    ("mount", "loc", "message"),
    [
        ({"rpy_deg": [False, 0, 0]}, ["body", "mount", "rpy_deg", 0], "expected a number"),
        ({"xyz": [0, 0]}, ["body", "mount", "xyz"], "expected a list of 3 numbers"),
        ({"xyz": [0, 0, "1"]}, ["body", "mount", "xyz", 2], "expected a number"),
        ({"quat": [0, 0, 0, 1]}, ["body", "mount", "quat"], "is not a known key here"),
    ],
)
@pytest.mark.parametrize("route", ["/v1/verify", "/v1/trajectory"])
def test_mount_is_validated_without_a_urdf_part(client, mount, loc, message, route):
    """The same field, the same refusals on both routes that take a URDF part."""
    body = {"robot": ROBOT, "devices": [device()], "mount": mount}
    if route == "/v1/trajectory":  # a valid body but for its mount
        body = {"robot": ROBOT, "trajectory": PATH, "cable_link": False, "mount": mount}
    response = client.post(route, json=body)
    assert message in refused_at(response, loc)
    assert {tuple(e["loc"][:2]) for e in response.json()["errors"]} == {("body", "mount")}


@pytest.mark.parametrize("route", ["/v1/spans", "/v1/verify", "/v1/verifications"])
def test_a_tolerance_below_the_servers_minimum_is_refused(client, route):
    body = {"tolerance_m": 1e-300}
    if route != "/v1/spans":
        body["devices"] = [device()]
    message = refused_at(client.post(route, json=body), ["body", "tolerance_m"])
    assert message == "= 1e-300 is below this server's minimum 1e-09 m"


def test_the_command_line_refuses_the_same_robot_files_with_exit_2(capsys, tmp_path):
    from cablespan.service.cli import main

    for change, field in (
        ({"evil": True}, "evil"),
        ({"name": "a\u202eb"}, "name"),
        ({"name": ["x"]}, "name"),
    ):
        path = tmp_path / "robot.json"
        path.write_text(json.dumps({**ROBOT, **change}), encoding="utf-8")
        code = main(["spans", "--robot", str(path), "--method", "sampled", "--samples", "2"])
        out, err = capsys.readouterr()
        assert (code, out) == (2, ""), err
        assert err.startswith("cablespan: error: "), err
        assert field in err and "Traceback" not in err


def test_obstacle_names_follow_the_name_rule_and_may_be_left_empty(client):
    box = {"center": [0, 0, 0], "half_size": [0.1, 0.1, 0.1]}
    for name, loc_ok in (("a\u202eb", False), ("x" * (MAX_NAME + 1), False), ("", True)):
        body = {"environment": {"boxes": [{**box, "name": name}]}, "max_nodes": 10}
        response = client.post("/v1/interference", json=body)
        if loc_ok:
            assert response.status_code != 422 or all(
                e["loc"][:3] != ["body", "environment", "boxes"] for e in response.json()["errors"]
            ), response.text[:300]
        else:
            refused_at(response, ["body", "environment", "boxes", 0, "name"])
