"""`cablespan verify`: the default CoGiRo × stabilizer table and JSON against a direct
`verify_spans` call, device files with relative meshes, and every bad input."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from cablespan.geometry.io.device_document import device_from_dict
from cablespan.geometry.io.mesh_files import export_mesh
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.span_mode.search import VerifyOptions, verify_spans
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.service.cli import main
from cablespan.service.documents import default_device_dict, default_device_mesh, default_robot_dict
from cablespan.service.documents import resolve_workspace as default_workspace

CONSOLE_SCRIPT = Path(sys.executable).parent / "cablespan"
ROW = re.compile(
    r"^(\S+)\s+(\S+)\s+(clear|contact|undecided)\s+(\d+\.\d{3})\s+(\d+\.\d{3})\s+(\d+\.\d{3})"
    r"\s+((?:\S+=-?\d+\.\d{2}°\s*)+)\s+(\d+)$"
)
# By construction of the example (examples/stabilizer.py): arm_x sweeps the free slab
# about the platform's y-z plane; arm_y crosses it and enters spans 1, 4, 5 and 8; arm_z,
# on its bracket above the platform's -y side, lies in spans 5 and 8.
ENTERED = {"arm_x": set(), "arm_y": {"1", "4", "5", "8"}, "arm_z": {"5", "8"}}


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def default_json() -> dict:
    """`cablespan verify --json` with every default, through the console script."""
    done = subprocess.run(
        [CONSOLE_SCRIPT, "verify", "--json"], capture_output=True, text=True, check=True
    )
    assert done.stderr == ""
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def direct():
    """The same inputs straight through the geometry core."""
    robot_data = default_robot_dict()
    spans = compute_spans(robot_from_dict(robot_data), default_workspace(None, robot_data))
    device = device_from_dict(default_device_dict(), default_device_mesh)
    return verify_spans(spans, JointSweep(device), VerifyOptions(tolerance_m=1e-3))


def box_stl(extents_mm: list[float], offset_mm: list[float]) -> bytes:
    box = trimesh.creation.box(extents=extents_mm)
    box.apply_translation(offset_mm)
    return export_mesh(np.asarray(box.vertices) * 1e-3, box.faces, "stl", units="mm")


def probe_device(**mesh: object) -> dict:
    """A 100 mm paddle turning about the platform x axis 2.2 m below it."""
    return {
        "name": "probe",
        "units": "mm",
        "links": [{"name": "paddle", "mesh": {"file": "paddle.stl", "units": "mm", **mesh}}],
        "joints": [
            {
                "name": "spin",
                "type": "revolute",
                "child": "paddle",
                "origin": {"xyz": [0, 0, -2200], "rpy_deg": [0, 90, 0]},
                "axis": [0, 0, 1],
                "range_deg": [0, 360],
            }
        ],
    }


def write_device(directory: Path, device: dict | str, name: str = "device.json") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "paddle.stl").write_bytes(box_stl([100, 20, 20], [50, 0, 0]))
    path = directory / name
    path.write_text(device if isinstance(device, str) else json.dumps(device), encoding="utf-8")
    return path


# ------------------------------------------------------------- the default run


def test_default_json_matches_a_direct_verification(default_json, direct):
    results = default_json["results"]
    assert len(results) == len(direct.pairs) == 24
    for r, p in zip(results, direct.pairs, strict=True):
        assert r["device"] == "cogiro-stabilizer"
        assert (r["cable"], r["link"], r["verdict"]) == (p.cable, p.link, p.verdict)
        assert r["lower_m"] == p.lower_m and r["upper_m"] == p.upper_m
        assert r["margin_m"] == p.margin_m == 0.002  # CoGiRo's 2 mm cable radius, no safety
        assert list(r["witness"]) == ["spin_x", "spin_y", "spin_z"]
        np.testing.assert_array_equal(list(r["witness"].values()), p.witness)
        np.testing.assert_array_equal(r["nearest_link"], p.nearest_link)
        assert r["nodes"] == p.nodes and r["queries"] == p.queries
    assert default_json["queries"] == direct.queries == sum(r["queries"] for r in results)


def test_default_verdicts_follow_the_stabilizer_construction(default_json):
    by_pair = {(r["cable"], r["link"]): r for r in default_json["results"]}
    assert {c for c, _ in by_pair} == {str(i) for i in range(1, 9)}
    for (cable, link), r in by_pair.items():
        expected = "contact" if cable in ENTERED[link] else "clear"
        assert r["verdict"] == expected, (cable, link)
        assert 0 <= r["upper_m"] - r["lower_m"] <= 1e-3  # the certified interval's tolerance
        if r["verdict"] == "clear":
            assert r["lower_m"] > r["margin_m"]
            # The upper bound is attained: re-measure the reported nearest points.
            gap = np.linalg.norm(np.subtract(r["nearest_link"], r["nearest_span"]))
            assert gap == pytest.approx(r["upper_m"], abs=1e-9)
        else:
            assert r["upper_m"] <= r["margin_m"]
    summary = default_json["summary"]
    assert summary["verdicts"] == {"clear": 18, "contact": 6, "undecided": 0, "uncertified": 0}
    assert summary["min_clearance_m"] == 0.0
    assert summary["worst"]["lower_m"] == 0.0 and summary["worst"]["link"] != "arm_x"
    # arm_x clears every span, by more than 6 cm (the example's design).
    assert min(r["lower_m"] for r in default_json["results"] if r["link"] == "arm_x") > 0.06
    timing = default_json["timing"]
    assert 0 < timing["spans_s"] < timing["total_s"] and 0 < timing["verify_s"] < timing["total_s"]


def test_table_has_24_rows_with_the_json_values(capsys, default_json):
    code, out, err = run(["verify"], capsys)
    assert code == 0 and err == ""
    title, header, *rows, footer, clearance = out.splitlines()
    assert title.startswith("robot CoGiRo, 8 cables; device cogiro-stabilizer, 3 links;")
    assert "tolerance 1 mm, safety margin 0 mm" in title
    assert header.split()[:6] == ["cable", "link", "verdict", "lower", "mm", "upper"]
    assert len(rows) == 24
    for row, r in zip(rows, default_json["results"], strict=True):
        cable, link, verdict, lower, upper, margin, witness, nodes = ROW.match(row).groups()
        assert (cable, link, verdict, int(nodes)) == (
            r["cable"],
            r["link"],
            r["verdict"],
            r["nodes"],
        )
        assert float(lower) == pytest.approx(r["lower_m"] * 1e3, abs=5e-4)
        assert float(upper) == pytest.approx(r["upper_m"] * 1e3, abs=5e-4)
        assert float(margin) == 2.0
        degrees = dict(item.rstrip("°").split("=") for item in witness.split())
        for name, value in r["witness"].items():
            assert float(degrees[name]) == pytest.approx(math.degrees(value), abs=5e-3)
    assert footer.startswith("verdicts: 18 clear, 6 contact, 0 undecided; worst: cable ")
    assert "minimum clearance 0.000 mm" in footer
    assert re.search(r"; \d+ distance queries$", footer)
    c = default_json["summary"]["clearance"]
    assert clearance == (
        f"true minimum clearance in [{c['lower_m'] * 1e3:.3f}, {c['upper_m'] * 1e3:.3f}] mm: "
        f"cable {c['cable']} × {c['link']}"
    )


# -------------------------------------------------------------------- device files


def test_device_file_with_relative_mesh_and_options(capsys, tmp_path):
    path = write_device(tmp_path / "probe", probe_device())
    argv = ["verify", "--json", "--device", str(path), "--margin", "0.01", "--tolerance", "2e-4"]
    code, out, err = run(argv, capsys)
    assert code == 0 and err == ""
    report = json.loads(out)
    assert [r["link"] for r in report["results"]] == ["paddle"] * 8
    for r in report["results"]:
        assert r["device"] == "probe" and r["margin_m"] == pytest.approx(0.012)
        assert r["verdict"] == "clear" and 0 <= r["upper_m"] - r["lower_m"] <= 2e-4
        # The paddle turns in the free slab like arm_x but is shorter: more room.
        assert r["lower_m"] > 0.2
    # The same mesh through a sub-directory path.
    sub = write_device(tmp_path / "nested", probe_device(file="meshes/paddle.stl"))
    (sub.parent / "meshes").mkdir()
    (sub.parent / "paddle.stl").rename(sub.parent / "meshes" / "paddle.stl")
    code, out2, _ = run(["verify", "--json", "--device", str(sub), "--margin", "0.01"], capsys)
    assert code == 0
    lowers = [r["lower_m"] for r in json.loads(out2)["results"]]
    assert lowers == pytest.approx([r["lower_m"] for r in report["results"]], abs=2e-4 + 1e-3)


def test_budget_exhaustion_is_undecided_not_an_error(capsys):
    code, out, _ = run(["verify", "--json", "--max-nodes", "1", "--tolerance", "1e-6"], capsys)
    assert code == 0
    report = json.loads(out)
    undecided = [r for r in report["results"] if r["verdict"] == "undecided"]
    assert undecided and report["summary"]["verdicts"]["undecided"] == len(undecided)
    assert all(r["nodes"] == 1 and r["lower_m"] <= r["margin_m"] < r["upper_m"] for r in undecided)


# ----------------------------------------------------------------------- bad input


def _joint(**changes: object) -> dict:
    device = probe_device()
    device["joints"][0].update(changes)
    return device


def _link_mesh(**mesh: object) -> dict:
    device = probe_device()
    device["links"][0]["mesh"] = mesh
    return device


BAD_DEVICES = {
    "unknown device unit": (
        probe_device() | {"units": "furlong"},
        "device.units: = 'furlong'; expected one of ['m', 'cm', 'mm', 'in']",
    ),
    "unknown mesh unit": (
        probe_device(units="inch"),
        "device.links[0].mesh.units: = 'inch'",
    ),
    "missing mesh unit": (
        _link_mesh(file="paddle.stl"),
        "device.links[0].mesh.units: is required for STL",
    ),
    "broken mesh": (
        probe_device(file="broken.stl"),
        "device.links[0].mesh: ",
    ),
    "zero-length axis": (
        _joint(axis=[0, 0, 0]),
        "device.joints[0].axis: = [0.0, 0.0, 0.0] has zero length",
    ),
    "range min above max": (
        _joint(range_deg=[90, 10]),
        "device.joints[0].range_deg: min = 90 is above max = 10",
    ),
    "missing mesh file": (
        probe_device(file="gone.stl"),
        "device.links[0].mesh.file: = 'gone.stl': no such file",
    ),
    "absolute mesh path": (
        probe_device(file="/etc/passwd", format="stl"),
        "device.links[0].mesh.file: = '/etc/passwd' is absolute",
    ),
    "escaping mesh path": (
        probe_device(file="../probe/paddle.stl"),
        "device.links[0].mesh.file: = '../probe/paddle.stl' leaves the device file's directory",
    ),
    "escaping symlink": (
        probe_device(file="link.stl"),
        "device.links[0].mesh.file: = 'link.stl' leaves the device file's directory",
    ),
    "upload reference in a file": (
        _link_mesh(upload="paddle", format="stl", units="mm"),
        "device.links[0].mesh.upload: upload references only work in a multipart HTTP request",
    ),
    "unknown joint type": (_joint(type="ball"), "device.joints[0].type: = 'ball'"),
    "missing links": ({"units": "mm"}, "device.links: is required"),
    "bad JSON": ('{"units": "mm",', "device.json: invalid JSON at line 1, column 16"),
}


@pytest.mark.parametrize("case", list(BAD_DEVICES))
def test_bad_device_is_one_line_naming_the_field(capsys, tmp_path, case):
    device, message = BAD_DEVICES[case]
    path = write_device(tmp_path / "probe", device)
    (path.parent / "broken.stl").write_bytes(b"solid broken\nfacet normal 0 0 1\nnonsense\n")
    outside = tmp_path / "outside.stl"
    outside.write_bytes((path.parent / "paddle.stl").read_bytes())
    (path.parent / "link.stl").symlink_to(outside)
    code, out, err = run(["verify", "--device", str(path)], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("cablespan: error: ")
    assert message in err, err


def test_broken_mesh_message_says_it_cannot_be_read(capsys, tmp_path):
    path = write_device(tmp_path / "probe", probe_device(file="broken.stl"))
    (path.parent / "broken.stl").write_bytes(b"\x00" * 84 + b"\x01\x02\x03")
    code, _, err = run(["verify", "--device", str(path)], capsys)
    assert code == 2
    assert re.match(r"cablespan: error: device\.links\[0\]\.mesh: .*(could not be read|no )", err)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--tolerance", "0"], "--tolerance: = 0.0; expected a positive number of metres"),
        (["--tolerance=-1e-3"], "--tolerance: = -0.001; expected a positive number"),
        (["--tolerance", "nan"], "--tolerance: = nan is not finite"),
        (["--margin=-0.01"], "--margin: = -0.01; expected a number >= 0"),
        (["--max-nodes", "0"], "--max-nodes: = 0; expected an integer >= 1"),
        (["--time-limit", "0"], "--time-limit: = 0.0; expected a positive number of seconds"),
        (["--max-triangles", "0"], "--max-triangles: = 0; expected an integer >= 1"),
        (["--max-triangles", "100"], "device.links[0].mesh: has 1280 triangles; at most 100"),
        (["--tolerance", "abc"], "argument --tolerance: invalid float value: 'abc'"),
        (["--method", "exact"], "argument --method: invalid choice: 'exact'"),
        (["--method", "sampled", "--samples", "0"], "--samples: = 0; expected an integer >= 1"),
        (["--device", "/no/such/device.json"], "--device: no such file: /no/such/device.json"),
    ],
)
def test_bad_option_is_one_line_naming_it(capsys, options, message):
    code, out, err = run(["verify", *options], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err


def test_triangle_cap_applies_to_a_device_file(capsys, tmp_path):
    path = write_device(tmp_path / "probe", probe_device())
    code, _, err = run(["verify", "--device", str(path), "--max-triangles", "11"], capsys)
    assert code == 2
    assert "device.links[0].mesh: has 12 triangles; at most 11 allowed per mesh" in err


@pytest.mark.slow
def test_console_script_exits_2_without_a_traceback(tmp_path):
    path = write_device(tmp_path / "probe", _joint(axis=[0, 0, 0]))
    done = subprocess.run(
        [CONSOLE_SCRIPT, "verify", "--device", str(path)], capture_output=True, text=True
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == (
        "cablespan: error: device.joints[0].axis: = [0.0, 0.0, 0.0] has zero length; "
        "expected a direction\n"
    )


def test_json_errors_are_one_json_object_on_stderr(capsys):
    """With --json a bad input is still exit 2 naming the field, as one JSON object on
    stderr (stdout, the results' stream, stays empty); without it, one line."""
    code, out, err = run(["verify", "--json", "--tolerance", "-1"], capsys)
    error = json.loads(err)
    assert (code, out) == (2, "")
    assert error["error"] == "invalid-input" and error["field"] == "--tolerance"
    assert error["exit_code"] == 2 and error["message"].startswith("--tolerance: ")
    code, out, err = run(["verify", "--tolerance", "-1"], capsys)
    assert code == 2 and err.startswith("cablespan: error: --tolerance: ")


@pytest.mark.parametrize(
    ("mode", "verdict"), [("span", "collision"), ("exact", "contact"), ("exact", "uncertified")]
)
def test_fail_on_names_only_verdicts_the_mode_gives(capsys, mode, verdict):
    """A gate on a verdict the mode never gives could never fail: refused before any
    computation, naming --fail-on and the mode's verdicts."""
    code, out, err = run(["verify", "--mode", mode, "--fail-on", verdict], capsys)
    assert (code, out) == (2, "")
    assert err.startswith(f"cablespan: error: --fail-on: = {verdict!r} is not a verdict of {mode}")
