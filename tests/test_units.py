"""``--units`` does what its help says, for every export of the command line.

STL and OBJ carry no unit: ``cablespan spans --export`` and ``cablespan verify --swept``
write their coordinates in the chosen unit (the metre coordinates divided by the unit's
length: 100 per metre in cm, 1000 in mm, 1/0.0254 in inches). GLB, glTF's one unit
being the metre, is always metres: ``--scene`` whatever ``--units`` says, and a GLB
export with another unit is refused (exit 2 naming ``--units``), as is a unit the
writer does not know, before anything is computed. The figures and the report state
their own units (millimetres for distances), independent of ``--units``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from cablespan.service.cli import main

# Metres per unit, written by hand (the units the --units help lists).
METRES_PER_UNIT = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres", "in": "inches"}
SAMPLED = ["--method", "sampled", "--samples", "3"]


def vertices(path) -> np.ndarray:
    mesh = trimesh.load(path, force="mesh", process=False)
    return np.asarray(mesh.vertices, dtype=float)


def scene_vertices(path) -> dict[str, np.ndarray]:
    """Each named node's vertices in the scene's frame (the GLB's own numbers)."""
    scene = trimesh.load(path, process=False)
    return {
        name: np.asarray(scene.geometry[scene.graph[name][1]].vertices, dtype=float)
        for name in scene.graph.nodes_geometry
    }


@pytest.mark.parametrize("fmt", ["stl", "obj"])
def test_spans_export_is_written_in_the_chosen_unit(tmp_path, capsys, fmt):
    metres = None
    for units, per in METRES_PER_UNIT.items():
        folder = tmp_path / units
        argv = ["spans", *SAMPLED, "--export", str(folder), "--format", fmt, "--units", units]
        assert main(argv) == 0
        assert f"meshes ({UNIT_NAMES[units]}, platform frame)" in capsys.readouterr().out
        got = vertices(folder / f"span_1.{fmt}")
        if metres is None:
            metres = got
            assert 5 < np.abs(metres).max() < 20  # CoGiRo's spans reach about 12 m
        # STL stores float32: compare to its precision.
        np.testing.assert_allclose(got * per, metres, rtol=2e-6, atol=1e-6)


@pytest.mark.parametrize("fmt", ["stl", "obj"])
def test_swept_volumes_are_written_in_the_chosen_unit(tmp_path, capsys, fmt):
    swept = {}
    for units in ("m", "mm", "in"):
        folder = tmp_path / units
        argv = ["verify", *SAMPLED, "--swept", str(folder), "--swept-format", fmt]
        assert main([*argv, "--units", units]) == 0
        out = capsys.readouterr().out
        assert f"swept volumes ({units}, platform frame" in out
        swept[units] = {p.name: vertices(p) for p in sorted(folder.iterdir())}
    assert sorted(swept["m"]) == [f"swept_arm_{a}.{fmt}" for a in "xyz"]
    for units in ("mm", "in"):
        for name, metres in swept["m"].items():
            per = METRES_PER_UNIT[units]
            np.testing.assert_allclose(swept[units][name] * per, metres, rtol=2e-6, atol=1e-6)
    # The stabilizer hangs about 2.8 m below the platform's origin: 2,800 in millimetres.
    assert 2000 < np.abs(swept["mm"]["swept_arm_x." + fmt]).max() < 4000


def test_the_scene_glb_is_in_metres_whatever_units_says(tmp_path, capsys):
    scenes = {}
    for units in ("m", "cm", "mm"):
        path = tmp_path / f"scene_{units}.glb"
        argv = ["verify", "--mode", "exact", "--scene", str(path), "--units", units]
        assert main(argv) == 0
        assert f"wrote the scene (m, platform frame) to {path}" in capsys.readouterr().err
        scenes[units] = scene_vertices(path)
    for units in ("cm", "mm"):
        assert scenes[units].keys() == scenes["m"].keys()
        for name, metres in scenes["m"].items():
            np.testing.assert_array_equal(scenes[units][name], metres)
    # Metres: the spans reach about 12 m from the platform, an arm is 0.63 m long.
    assert 5 < np.abs(scenes["m"]["span_1"]).max() < 20
    assert 0.5 < np.ptp(scenes["m"]["link_arm_x"], axis=0).max() < 1.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["spans", "--export", "OUT", "--format", "glb", "--units", "mm"], "GLB is always"),
        (["spans", "--units", "ft"], "expected one of"),
        (["verify", "--swept", "OUT", "--swept-format", "glb", "--units", "cm"], "GLB is always"),
        (["verify", "--units", "km"], "expected one of"),
        (["verify", "--swept", "OUT", "--units", "yard", "--json"], "expected one of"),
    ],
)
def test_units_it_cannot_honour_are_refused_naming_the_option(tmp_path, capsys, argv, message):
    out_dir = tmp_path / "out"
    argv = [str(out_dir) if a == "OUT" else a for a in argv]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and not out_dir.exists()  # refused before anything is computed
    if "--json" in argv:
        error = json.loads(err)
        assert error["field"] == "--units" and message in error["message"]
    else:
        assert err.startswith("cablespan: error: --units: = ") and message in err


def test_the_help_says_what_units_applies_to(capsys):
    for command in ("spans", "verify"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "m (default), cm, mm or in" in text
        assert "GLB" in text and "always metres" in text


def test_figures_and_the_report_do_not_depend_on_units(tmp_path, capsys):
    """The clearance chart labels its axis in millimetres, whatever --units (the
    STL/OBJ exports') says: the same bytes with --units m and --units in."""
    files = {}
    for units in ("m", "in"):
        figure = tmp_path / f"clearance_{units}.png"
        argv = ["verify", *SAMPLED, "--figure", str(figure), "--units", units]
        assert main(argv) == 0
        capsys.readouterr()
        files[units] = figure.read_bytes()
    assert files["m"].startswith(b"\x89PNG") and files["m"] == files["in"]
