"""The design space of a study: paths into the documents, the samplers, applying a
point (cablespan.geometry.design.study_space), checked against values computed by
hand or by counting."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cablespan.geometry.design.study_space import (
    Parameter,
    apply_point,
    grid_size,
    number_at,
    parameter,
    parse_path,
    path_text,
    sample,
)
from cablespan.geometry.errors import InputError

DOC = {
    "robot": {"cables": [{"name": "1", "base_anchor": [1.0, 2.0, 3.0]}], "radius": 0.01},
    "safety_margin_m": 0,
    "flag": True,
}


def test_paths_read_as_the_fields_of_an_error():
    assert parse_path("robot.cables[0].base_anchor[2]", "p") == (
        "robot",
        "cables",
        0,
        "base_anchor",
        2,
    )
    assert path_text(("robot", "cables", 0, "base_anchor", 2)) == "robot.cables[0].base_anchor[2]"
    assert number_at(DOC, parse_path("robot.cables[0].base_anchor[2]", "p"), "p") == 3.0
    assert number_at(DOC, ("safety_margin_m",), "p") == 0.0


@pytest.mark.parametrize(
    ("path", "words"),
    [
        ("robot..cables", "not a path"),
        ("robot.cables[x]", "not a path"),
        ("robot.", "ends with '.'"),
        ("[0].robot", "not a list"),
        ("[0]robot", "not a path"),
        ("robot.cable[0]", "has no key 'cable'"),
        ("robot.cables[1].base_anchor[0]", "robot.cables has 1 items, no [1]"),
        ("robot.cables[0].base_anchor[0].x", "is not an object"),
        ("robot.cables[0]", "is not a number"),
        ("robot.cables[0].name", "is not a number"),
        ("flag", "is not a number"),
    ],
)
def test_an_unknown_path_is_refused_naming_the_parameter(path, words):
    with pytest.raises(InputError) as exc:
        parameter(path, {"range": [0, 1]}, DOC, "parameters[3]")
    assert exc.value.field == "parameters[3].path"
    assert words in exc.value.message


@pytest.mark.parametrize(
    ("values", "field", "words"),
    [
        ({"range": [1.0, 1.0]}, "parameters[0].range", "is empty"),
        ({"range": [2.0, 1.0]}, "parameters[0].range", "is empty"),
        ({"values": []}, "parameters[0].values", "is empty"),
        ({"values": [1.0, float("nan")]}, "parameters[0].values[1]", "finite"),
        ({"range": [0, 1], "values": [0]}, "parameters[0]", "exactly one"),
        ({}, "parameters[0]", "exactly one"),
    ],
)
def test_an_empty_range_or_list_is_refused_naming_the_field(values, field, words):
    with pytest.raises(InputError) as exc:
        parameter("safety_margin_m", values, DOC, "parameters[0]")
    assert exc.value.field == field
    assert words in exc.value.message


def _range(lo, hi, path="a") -> Parameter:
    return Parameter(path, (path,), lo, hi)


def test_the_grid_is_the_full_factorial_with_the_ends_included():
    a = _range(0.0, 1.0, "a")
    b = Parameter("b", ("b",), 5.0, 7.0, (5.0, 7.0))
    pts = sample([a, b], "grid", levels=3)
    assert pts.tolist() == [
        [0.0, 5.0],
        [0.0, 7.0],
        [0.5, 5.0],
        [0.5, 7.0],
        [1.0, 5.0],
        [1.0, 7.0],
    ]
    assert grid_size([a, b], 3) == 6
    assert sample([a], "grid", levels=1).tolist() == [[0.5]]


@pytest.mark.parametrize("kind", ["sobol", "lhs", "random"])
def test_samplers_are_seeded_and_stay_in_their_ranges(kind):
    ps = [_range(-2.0, 3.0, "a"), _range(10.0, 10.5, "b")]
    one = sample(ps, kind, points=50, seed=7)
    assert one.shape == (50, 2) and one.dtype == np.float64
    assert np.array_equal(one, sample(ps, kind, points=50, seed=7))  # bit for bit
    assert not np.array_equal(one, sample(ps, kind, points=50, seed=8))
    assert (one[:, 0] >= -2.0).all() and (one[:, 0] <= 3.0).all()
    assert (one[:, 1] >= 10.0).all() and (one[:, 1] <= 10.5).all()


def test_a_latin_hypercube_puts_one_point_in_each_stratum_of_each_axis():
    n = 40
    pts = sample([_range(0.0, 4.0, "a"), _range(-1.0, 1.0, "b")], "lhs", points=n, seed=1)
    for j, (lo, hi) in enumerate([(0.0, 4.0), (-1.0, 1.0)]):
        strata = np.floor((pts[:, j] - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata.tolist()) == list(range(n))


def test_sobol_points_are_a_prefix_of_a_larger_study_and_balanced_at_powers_of_two():
    ps = [_range(0.0, 1.0, "a")]
    assert np.array_equal(
        sample(ps, "sobol", points=5, seed=2), sample(ps, "sobol", points=8, seed=2)[:5]
    )
    # 2^k scrambled Sobol' points put one point in each of the 2^k equal cells.
    cells = np.floor(sample(ps, "sobol", points=16, seed=2)[:, 0] * 16).astype(int)
    assert sorted(cells.tolist()) == list(range(16))


def test_a_list_parameter_takes_only_its_values_each_about_equally_often():
    p = Parameter("m", ("m",), 0.0, 0.02, (0.0, 0.01, 0.02))
    pts = sample([p], "random", points=3000, seed=0)[:, 0]
    assert set(pts.tolist()) == {0.0, 0.01, 0.02}
    counts = [int((pts == v).sum()) for v in (0.0, 0.01, 0.02)]
    assert min(counts) > 900


def test_applying_a_point_changes_a_copy_only():
    ps = [
        parameter("robot.cables[0].base_anchor[1]", {"range": [0, 5]}, DOC, "p0"),
        parameter("safety_margin_m", {"values": [0.0, 0.1]}, DOC, "p1"),
    ]
    out = apply_point(DOC, ps, [4.5, 0.1])
    assert out["robot"]["cables"][0]["base_anchor"] == [1.0, 4.5, 3.0]
    assert out["safety_margin_m"] == 0.1
    assert DOC["robot"]["cables"][0]["base_anchor"] == [1.0, 2.0, 3.0]
    assert DOC["safety_margin_m"] == 0


def test_applying_a_point_copies_only_the_paths_it_changes():
    """The parts no parameter touches are shared with the base (a device's meshes are
    not copied for every point); the base never changes."""
    doc = {
        "robot": {"cables": [{"base_anchor": [1.0, 2.0, 3.0]}, {"base_anchor": [4.0, 5.0, 6.0]}]},
        "devices": [{"links": [{"mesh": {"vertices": [[0.0, 0.0, 0.0]]}}]}],
    }
    before = json.dumps(doc, sort_keys=True)
    ps = [parameter("robot.cables[0].base_anchor[1]", {"range": [0, 5]}, doc, "p0")]
    out = apply_point(doc, ps, [4.5])
    assert out["robot"]["cables"][0]["base_anchor"] == [1.0, 4.5, 3.0]
    assert out["robot"]["cables"][0] is not doc["robot"]["cables"][0]
    assert out["robot"]["cables"][1] is doc["robot"]["cables"][1]
    assert out["devices"] is doc["devices"]
    assert json.dumps(doc, sort_keys=True) == before


def test_an_unknown_sampler_or_a_missing_count_is_refused():
    with pytest.raises(InputError) as exc:
        sample([_range(0, 1)], "halton", points=4)
    assert exc.value.field == "sampler.kind"
    with pytest.raises(InputError) as exc:
        sample([_range(0, 1)], "lhs", points=None)
    assert exc.value.field == "sampler.points"
