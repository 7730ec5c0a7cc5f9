"""`cablespan spans`: the table, the JSON, mesh export and every bad input.

Most cases call `cablespan.service.cli.main` in-process (fast); a few run the installed
console script to check real exit codes and that no traceback reaches stderr.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.geometry.errors import BudgetExceeded
from cablespan.service.cli import main
from scipy.spatial import ConvexHull

REPO = Path(__file__).resolve().parents[1]
CASPR = REPO / "tests" / "data" / "caspr"
CONSOLE_SCRIPT = Path(sys.executable).parent / "cablespan"
FACES_BY_CASE = {
    "apex_in_box": 6,
    "one_visible": 9,
    "two_visible": 10,
    "three_visible": 9,
    "flat_pyramid": 5,
}
ROW = re.compile(r"^(\S+)\s+(\w+)\s+(\d+)\s+((?:-?\d+\.\d{4}\s+){6})(\d+\.\d{3})\s+(\S+)$")

SMALL_WORKSPACE = {
    "position": {"min": [-0.5, -0.5, 1.5], "max": [0.5, 0.5, 2.0]},
    "orientation": {"min": [-5, -5, -5], "max": [5, 5, 5]},
}


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def spans_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    code, out, err = run(["spans", "--json", *argv], capsys)
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(scope="module")
def cogiro() -> dict:
    """`cablespan spans --json` on the embedded default, through the console script."""
    done = subprocess.run(
        [CONSOLE_SCRIPT, "spans", "--json"], capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout)


def write_json(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def tiny_robot(**changes: object) -> dict:
    robot = {
        "name": "tiny",
        "euler": "XYZ",
        "cables": [
            {"name": "a", "base_anchor": [-3.0, -3.0, 4.0], "platform_anchor": [-0.2, -0.2, 0.0]},
            {"name": "b", "base_anchor": [3.0, 3.0, 4.0], "platform_anchor": [0.2, 0.2, 0.0]},
        ],
    }
    robot.update(changes)
    return robot


# ----------------------------------------------------------------------- the table


def test_table_lists_the_eight_cogiro_cables_with_their_spans(capsys, cogiro):
    code, out, err = run(["spans"], capsys)
    assert code == 0 and err == ""
    header, columns, *rows = out.splitlines()
    assert header.startswith("robot CoGiRo, 8 cables; method certified, tolerance 1e-06 m,")
    assert "certified: yes" in header
    assert re.search(r"; \d+ ms$", header)
    assert "box min x y z (m)" in columns and "volume (m³)" in columns and "gap (µm)" in columns
    assert len(rows) == 8
    for row, span in zip(rows, cogiro["spans"], strict=True):
        cable, case, faces, boxes, volume, gap_um = ROW.match(row).groups()
        assert cable == span["cable"] and case == span["case"] == "one_visible"
        assert int(faces) == len(span["faces"]) == 9
        box = [float(v) for v in boxes.split()]
        np.testing.assert_allclose(box[:3], span["box"]["min"], atol=5e-5)
        np.testing.assert_allclose(box[3:], span["box"]["max"], atol=5e-5)
        assert float(volume) == pytest.approx(span["volume"], abs=5e-4)
        assert 0 < float(gap_um) <= 1.0  # the certified gap stays within the 1 µm tolerance
        assert float(gap_um) == pytest.approx(span["certified_gap"] * 1e6, abs=5e-4)
    assert [r.split()[0] for r in rows] == [str(i) for i in range(1, 9)]


def test_sampled_table_says_not_certified_and_has_no_gap(capsys):
    code, out, _ = run(["spans", "--method", "sampled", "--samples", "3"], capsys)
    assert code == 0
    header, _, *rows = out.splitlines()
    assert "method sampled, 3 samples per axis, 729 poses; certified: no" in header
    assert len(rows) == 8 and all(row.split()[-1] == "-" for row in rows)


# ------------------------------------------------------------------------ the JSON


def test_json_is_the_machine_format_of_the_certified_cogiro_spans(cogiro):
    assert cogiro["robot"] == "CoGiRo"
    assert cogiro["method"] == "certified" and cogiro["certified"] is True
    assert cogiro["tolerance_m"] == 1e-6 and cogiro["samples_per_axis"] is None
    assert [s["cable"] for s in cogiro["spans"]] == [str(i) for i in range(1, 9)]
    for span in cogiro["spans"]:
        assert len(span["faces"]) == FACES_BY_CASE[span["case"]]
        assert len(span["visible_faces"]) == 1
        lo, hi = np.array(span["box"]["min"]), np.array(span["box"]["max"])
        att_lo, att_hi = (
            np.array(span["attained_box"]["min"]),
            np.array(span["attained_box"]["max"]),
        )
        assert np.all(lo <= att_lo) and np.all(att_hi <= hi)  # certified box holds the attained
        assert 0 < span["certified_gap"] <= 1e-6


def test_json_faces_obey_the_membership_rule(cogiro):
    """x is in a span iff normal · (x − point) <= 0 for every face: the vertices,
    the apex and the box centre are in; a point just beyond the box is out."""
    for span in cogiro["spans"]:
        normals = np.array([f["normal"] for f in span["faces"]])
        points = np.array([f["point"] for f in span["faces"]])
        vertices = np.array(span["vertices"])

        def signed(x: np.ndarray, normals=normals, points=points) -> np.ndarray:
            return np.einsum("fk,pfk->pf", normals, x[:, None, :] - points[None])

        assert np.all(signed(vertices) <= 1e-9)
        lo, hi = np.array(span["box"]["min"]), np.array(span["box"]["max"])
        inside = np.array([span["apex"], 0.5 * (lo + hi)])
        assert np.all(signed(inside) <= 1e-9)
        outside = np.array([hi + 1e-3, lo - 1e-3])
        assert np.all(signed(outside).max(axis=1) > 0)
        # An independent hull of the box corners and the apex has the same volume.
        corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij")).reshape(3, -1).T
        hull = ConvexHull(np.vstack([corners, span["apex"]]))
        assert span["volume"] == pytest.approx(hull.volume, rel=1e-12)


def test_sampled_json_boxes_lie_inside_the_certified_ones(capsys, cogiro):
    sampled = spans_json(["--method", "sampled", "--samples", "3"], capsys)
    assert sampled["method"] == "sampled" and sampled["certified"] is False
    assert sampled["samples_per_axis"] == 3 and sampled["poses"] == 3**6
    for s, c in zip(sampled["spans"], cogiro["spans"], strict=True):
        assert np.all(np.array(c["box"]["min"]) <= s["box"]["min"])
        assert np.all(np.array(s["box"]["max"]) <= c["box"]["max"])
        assert s["certified_gap"] == 0.0


def test_tolerance_sets_the_certified_gap(capsys):
    coarse = spans_json(["--tolerance", "1e-4"], capsys)
    assert coarse["tolerance_m"] == 1e-4
    gaps = [s["certified_gap"] for s in coarse["spans"]]
    assert max(gaps) <= 1e-4 and max(gaps) > 1e-6  # coarser than the default run


@pytest.fixture
def cogiro_workspace(tmp_path) -> str:
    """CoGiRo's default workspace as a file (a CASPR robot has its own, or none)."""
    from cablespan.service.documents import default_workspace_dict

    return str(write_json(tmp_path / "cogiro_workspace.json", default_workspace_dict()))


def test_caspr_cogiro_gives_the_same_spans_as_the_embedded_json(capsys, cogiro, cogiro_workspace):
    argv = ["--robot", str(CASPR / "CoGiRo_cables.xml"), "--workspace", cogiro_workspace]
    from_xml = spans_json(argv, capsys)
    assert from_xml["spans"] == cogiro["spans"]
    assert from_xml["notes"] == cogiro["notes"] == []  # the workspace was given


CASPR_NOTE = (
    "workspace from CASPR bodies q_min/q_max (joint SPATIAL_EULER_XYZ: the robot's 'XYZ' "
    "Euler angles)"
)


def test_caspr_bodies_q_range_is_the_workspace_and_says_so(capsys):
    """Without --workspace a CASPR robot's workspace is its bodies' q_min/q_max:
    CoGiRo_bodies.xml gives x in [-7, 7], y in [-5, 5], z in [0, 5] m and every angle in
    [-3.1416, 3.1416] rad, a full turn about each axis. Every direction of a − p is then
    reached, so each certified box is the cube of half-width max |a − p| over the
    position box, reached at one of its corners (a convex function): computed here by
    hand, independently of the enclosure."""
    xml = str(CASPR / "CoGiRo_cables.xml")
    data = spans_json(["--robot", xml], capsys)
    assert data["notes"] == [CASPR_NOTE]
    corners = np.array([[x, y, z] for x in (-7, 7) for y in (-5, 5) for z in (0, 5)], float)
    anchors = np.array(json.loads((REPO / "geometry/data/cogiro.json").read_text())["cables"])
    for span, cable in zip(data["spans"], anchors, strict=True):
        reach = np.linalg.norm(np.asarray(cable["base_anchor"]) - corners, axis=1).max()
        assert span["case"] == "apex_in_box"
        for bound, sign in ((span["box"]["max"], 1), (span["box"]["min"], -1)):
            half = sign * np.asarray(bound)
            assert np.all(half >= reach) and np.all(half <= reach + 1e-5), (half, reach)
    code, out, _ = run(["spans", "--robot", xml], capsys)
    assert code == 0 and out.splitlines()[-1] == f"note: {CASPR_NOTE}"


def test_a_robot_without_a_workspace_is_an_error_naming_workspace(capsys, tmp_path):
    """No silent fallback to CoGiRo's workspace: a robot file without one (a JSON robot
    without default_workspace, a CASPR cables file without bodies q_min/q_max), given
    without --workspace, exits 2 naming --workspace, for spans and verify alike."""
    robot = write_json(tmp_path / "robot.json", tiny_robot())
    lone = tmp_path / "lone_cables.xml"  # no bodies file beside it
    lone.write_bytes((CASPR / "CoGiRo_cables.xml").read_bytes())
    bodies = (CASPR / "CoGiRo_bodies.xml").read_text(encoding="utf-8")
    no_range = tmp_path / "no_range_bodies.xml"
    no_range.write_text(
        bodies.replace(' q_min="-7.0 -5.0 0.0 -3.1416 -3.1416 -3.1416"', "").replace(
            ' q_max="7.0 5.0 5.0 3.1416 3.1416 3.1416"', ""
        ),
        encoding="utf-8",
    )
    assert "q_min" not in no_range.read_text(encoding="utf-8")
    for command in ("spans", "verify"):
        for argv, name in (
            (["--robot", str(robot)], "robot 'tiny'"),
            (["--robot", str(lone)], "robot 'robot'"),
            (["--robot", str(lone), "--bodies", str(no_range)], "robot 'CoGiRo'"),
        ):
            code, out, err = run([command, *argv], capsys)
            assert (code, out) == (2, ""), err
            assert err.startswith("cablespan: error: --workspace: is required: "), err
            assert f"{name} has no default_workspace" in err
            assert len(err.splitlines()) == 1
    # The embedded robot keeps CoGiRo's default workspace.
    assert spans_json([], capsys)["notes"] == []


def test_cable_radius_applies_to_every_cable(capsys, cogiro, cogiro_workspace):
    """CASPR files carry no radius (0); --cable-radius sets one for every cable, for a
    CASPR file as for a JSON robot, and the spans do not depend on it."""
    xml = str(CASPR / "CoGiRo_cables.xml")
    plain = spans_json(["--robot", xml, "--workspace", cogiro_workspace], capsys)
    given = spans_json(
        ["--robot", xml, "--cable-radius", "0.003", "--workspace", cogiro_workspace], capsys
    )
    assert [s["cable"] for s in given["spans"]] == [s["cable"] for s in plain["spans"]]
    assert given["spans"] == plain["spans"] == cogiro["spans"]
    from cablespan.service.cli import build_parser
    from cablespan.service.cli.arguments import load_robot_and_workspace

    for argv, radius in (
        (["--robot", xml], 0.0),
        (["--robot", xml, "--cable-radius", "0.003"], 0.003),
        (["--cable-radius", "0.001"], 0.001),
    ):
        args = build_parser().parse_args(["spans", *argv])
        robot, _, _ = load_robot_and_workspace(args)
        assert np.all(robot.radii == radius)


def test_workspace_file_and_robot_default_workspace(capsys, tmp_path):
    ws = write_json(tmp_path / "ws.json", SMALL_WORKSPACE)
    robot = write_json(tmp_path / "robot.json", tiny_robot(default_workspace=SMALL_WORKSPACE))
    with_file = spans_json(["--robot", str(robot), "--workspace", str(ws)], capsys)
    with_default = spans_json(["--robot", str(robot)], capsys)
    assert with_file == with_default
    assert with_file["robot"] == "tiny" and [s["cable"] for s in with_file["spans"]] == ["a", "b"]
    # Zero rotation and a single position: A = a − p exactly, a flat (point) box.
    still = {"position": {"min": [0, 0, 1], "max": [0, 0, 1]}, "orientation": {"min": [0] * 3}}
    still["orientation"]["max"] = [0, 0, 0]
    point = spans_json(["--robot", str(robot), "--workspace", str(write_json(ws, still))], capsys)
    for span, cable in zip(point["spans"], tiny_robot()["cables"], strict=True):
        expected = np.array(cable["base_anchor"]) - [0, 0, 1]
        assert np.all(np.array(span["box"]["min"]) <= expected)
        assert np.all(expected <= span["box"]["max"])
        np.testing.assert_allclose(span["box"]["max"], expected, atol=1e-6)


# ---------------------------------------------------------------------- mesh export


@pytest.mark.parametrize("file_type", ["stl", "obj", "glb"])
def test_export_writes_one_closed_mesh_per_cable(capsys, tmp_path, cogiro, file_type):
    out_dir = tmp_path / "meshes"
    code, out, _ = run(["spans", "--export", str(out_dir), "--format", file_type], capsys)
    assert code == 0
    note = out.splitlines()[-1]
    assert note.startswith(f"wrote 8 {file_type.upper()} meshes (metres, platform frame) to")
    files = sorted(out_dir.iterdir())
    assert [f.name for f in files] == [f"span_{i}.{file_type}" for i in range(1, 9)]
    for path, span in zip(files, cogiro["spans"], strict=True):
        mesh = trimesh.load(path, file_type=file_type, force="mesh")
        assert mesh.is_watertight
        assert mesh.volume == pytest.approx(span["volume"], rel=1e-6)


def test_export_with_json_keeps_stdout_pure_json(capsys, tmp_path):
    code, out, err = run(["spans", "--json", "--export", str(tmp_path)], capsys)
    assert code == 0
    assert len(json.loads(out)["spans"]) == 8
    assert err.startswith("wrote 8 STL meshes") and len(list(tmp_path.glob("span_*.stl"))) == 8


def test_export_file_names_are_safe(capsys, tmp_path):
    robot = tiny_robot(default_workspace=SMALL_WORKSPACE)
    robot["cables"][0]["name"] = "../up"
    robot["cables"][1]["name"] = "a b"
    path = write_json(tmp_path / "robot.json", robot)
    code, _, _ = run(["spans", "--robot", str(path), "--export", str(tmp_path / "m")], capsys)
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["span_.._up.stl", "span_a_b.stl"]


# ----------------------------------------------------------------------- bad input

BAD_WORKSPACE_MIN_ABOVE_MAX = {
    "position": {"min": [-1, -1, 3.5], "max": [1, 1, 3]},
    "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]},
}


def _robot_with(cable_change: dict | None = None, **changes: object) -> dict:
    robot = tiny_robot(**changes)
    if cable_change:
        robot["cables"][0].update(cable_change)
    return robot


BAD_JSON_FILES = {
    "min above max": (
        "--workspace",
        json.dumps(BAD_WORKSPACE_MIN_ABOVE_MAX),
        "workspace.position.min[2]: = 3.5 is above workspace.position.max[2] = 3",
    ),
    "NaN literal": (
        "--workspace",
        '{"position": {"min": [0, 0, NaN], "max": [1, 1, 3]},'
        ' "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]}}',
        "workspace.position.min[2]: = nan is not finite",
    ),
    "Infinity literal": (
        "--robot",
        json.dumps(_robot_with({"base_anchor": [1.0, float("inf"), 0.0]})),
        "robot.cables[0].base_anchor[1]: = inf is not finite",
    ),
    "overflowing number": (
        "--robot",
        json.dumps(_robot_with()).replace("-3.0, -3.0, 4.0", "-3.0, 1e400, 4.0", 1),
        "robot.cables[0].base_anchor[1]: = inf is not finite",
    ),
    "overflowing integer": (
        "--robot",
        json.dumps(_robot_with()).replace("-3.0, -3.0, 4.0", "-3.0, 1" + "0" * 400 + ", 4.0", 1),
        "robot.cables[0].base_anchor[1]: = inf is not finite",
    ),
    "wrong shape": (
        "--robot",
        json.dumps(_robot_with({"platform_anchor": [0.0, 0.0]})),
        "robot.cables[0].platform_anchor: expected a list of 3 numbers, got [0.0, 0.0]",
    ),
    "string coordinate": (
        "--robot",
        json.dumps(_robot_with({"base_anchor": [0, "1", 0]})),
        "robot.cables[0].base_anchor[1]: expected a number, got '1'",
    ),
    "unknown Euler sequence": (
        "--robot",
        json.dumps(_robot_with(euler="XYQ")),
        "robot.euler: unknown Euler sequence 'XYQ'",
    ),
    "no cables": ("--robot", json.dumps(_robot_with(cables=[])), "robot.cables: must contain"),
    "duplicate cable names": (
        "--robot",
        json.dumps(_robot_with({"name": "b"})),
        "robot.cables[1].name: duplicate cable name 'b'",
    ),
    "negative radius": (
        "--robot",
        json.dumps(_robot_with({"radius": -0.01})),
        "robot.cables[0].radius: = -0.01 must be >= 0",
    ),
    "missing key": (
        "--workspace",
        '{"position": {"min": [0, 0, 0], "max": [1, 1, 1]}}',
        "workspace.orientation: is required",
    ),
    "not an object": ("--workspace", "[1, 2]", "workspace: expected an object, got list"),
    "invalid JSON": (
        "--workspace",
        '{"position": {"min": [0, 0, 0],\n  "max": [1, 1, 1]]}',
        "ws.json: invalid JSON at line 2, column 19: Expecting ',' delimiter",
    ),
    "empty file": ("--robot", "", "ws.json: invalid JSON at line 1, column 1: Expecting value"),
    "unparseable XML": (
        "--robot",
        "<cables><cable_set",
        "bad_cables.xml: unparseable XML: unclosed token: line 1",
    ),
    "XML with the wrong root": (
        "--robot",
        "<bodies_system/>",
        "bad_cables.xml: root element is <bodies_system>, expected <cables>",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_JSON_FILES))
def test_bad_input_file_exits_2_with_one_line_naming_the_field(capsys, tmp_path, case):
    option, text, expected = BAD_JSON_FILES[case]
    name = "bad_cables.xml" if text.startswith("<") else "ws.json"
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    code, out, err = run(["spans", option, str(path)], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("cablespan: error: ")
    assert expected in err.replace(str(tmp_path) + "/", "")


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["spans", "--robot", "missing.json"], "--robot: no such file: missing.json"),
        (["spans", "--workspace", "missing.json"], "--workspace: no such file: missing.json"),
        (["spans", "--samples", "x"], "argument --samples: invalid int value: 'x'"),
        (["spans", "--method", "sampled", "--samples", "0"], "--samples: = 0; expected an integer"),
        (
            ["spans", "--method", "sampled", "--samples", "41"],
            "--samples: = 41 is above this server's maximum 15",
        ),
        (["spans", "--tolerance", "0"], "--tolerance: = 0.0; expected a positive number"),
        (["spans", "--tolerance", "nan"], "--tolerance: = nan; expected a positive number"),
        (["spans", "--method", "exact"], "argument --method: invalid choice: 'exact'"),
        (["spans", "--format", "glb"], "--format: needs --export DIR"),
        (["spans", "--bodies", "b.xml"], "--bodies: only applies to a CASPR --robot"),
        (["spans", "--cable-radius", "-0.001"], "--cable-radius: = -0.001 must be finite"),
        (["spans", "--cable-radius", "inf"], "--cable-radius: = inf must be finite"),
        (["spans", "--robot", "."], "--robot: is a directory, expected a file: ."),
        (["spans", "--robot", str(CASPR / "CoGiRo_cables.xml"), "--cable-set", "x"], "x'>"),
        (["span"], "argument COMMAND: invalid choice: 'span'"),
        ([], "the following arguments are required: COMMAND"),
    ],
)
def test_bad_command_line_exits_with_one_line(capsys, argv, expected):
    code, out, err = run(argv, capsys)
    assert code == 2
    assert out == "" and err.count("\n") == 1
    assert err.startswith("cablespan: error: ") and expected in err


def test_budget_exceeded_exits_3_with_one_line(capsys, monkeypatch):
    """Not a bad input but a computation the node budget cannot finish: exit 3 (never
    1, the code of a failed --fail-on gate)."""

    def over_budget(*args, **kwargs):
        raise BudgetExceeded("certified enclosure exceeded 5000000 nodes at tolerance 1e-300 m")

    monkeypatch.setattr("cablespan.service.cli.spans.spans", over_budget)
    code, out, err = run(["spans", "--tolerance", "1e-9"], capsys)
    assert (code, out) == (3, "")
    assert (
        err
        == "cablespan: error: certified enclosure exceeded 5000000 nodes at tolerance 1e-300 m\n"
    )


def test_non_utf8_file_is_named(capsys, tmp_path):
    path = tmp_path / "robot.json"
    path.write_bytes(b'{"name": "\xff"}')
    code, _, err = run(["spans", "--robot", str(path)], capsys)
    assert code == 2 and f"--robot: {path} is not UTF-8 text (byte 10)" in err


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            '{"position": {"min": [0, 0, 0], "max": [1, 1, 1]},'
            ' "orientation": {"min": [-1, -1, -1], "max": [1, Infinity, 1]}}',
            "workspace.orientation.max[1]: = inf is not finite",
        ),
        ("{", "invalid JSON at line 1, column 2"),
    ],
)
def test_console_script_exits_2_without_traceback(tmp_path, text, expected):
    path = tmp_path / "ws.json"
    path.write_text(text)
    done = subprocess.run(
        [CONSOLE_SCRIPT, "spans", "--workspace", str(path)], capture_output=True, text=True
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert expected in done.stderr
