"""The one table of limits and defaults (cablespan.geometry.limits) and what is
derived from it: the settings, the option dataclasses, the command line's defaults,
help and caps, the HTTP request models and their OpenAPI bounds, docs/limits.md."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cablespan.geometry import limits
from cablespan.geometry.errors import InputError
from cablespan.geometry.limits import LIMITS, limit, markdown_table, with_table
from cablespan.geometry.options import DeviceLimits, ExactOptions, SweptOptions, VerifyOptions
from cablespan.service.cli import main
from cablespan.service.documents import device_limits, parse_urdf_device
from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings, default_settings, get_settings
from fastapi.testclient import TestClient

REPO = Path(__file__).resolve().parent.parent


def test_docs_limits_table_is_generated_from_the_table():
    text = (REPO / "docs" / "limits.md").read_text(encoding="utf-8")
    assert text == with_table(text), "docs/limits.md is stale: make docs"
    for entry in LIMITS:
        assert f"| `{entry.name}` |" in text
        if entry.setting:
            assert f"`{entry.env}`" in text


def test_every_setting_of_the_table_is_a_settings_field_with_its_default_and_range():
    defaults = default_settings()
    names = [e.name for e in limits.SETTINGS]
    assert names == list(Settings.model_fields)  # every field is an entry, and vice versa
    for entry in limits.SETTINGS:
        if entry.default is not None:  # workers: the number of cores
            expected = Path(entry.default) if entry.kind == "path" else entry.default
            assert getattr(defaults, entry.name) == expected
        assert Settings.model_fields[entry.name].description == entry.doc
        schema = Settings.model_json_schema()["properties"][entry.name]
        if entry.minimum is not None:
            assert schema["minimum"] == entry.minimum
        if entry.exclusive_minimum is not None:
            assert schema["exclusiveMinimum"] == entry.exclusive_minimum
    with pytest.raises(ValueError, match="max_samples"):
        Settings(max_samples=41)  # the library's own cap bounds the setting


def test_option_dataclass_defaults_are_the_table_defaults():
    span, exact, device = VerifyOptions(), ExactOptions(), DeviceLimits()
    assert span.tolerance_m == exact.tolerance_m == limit("tolerance_m").default
    assert span.max_nodes == limit("span_max_nodes").default == 20_000
    assert exact.max_nodes == limit("exact_max_nodes").default == 50_000
    assert exact.workers == limit("exact_workers").default
    assert device.max_triangles == default_settings().max_triangles
    assert device.max_magnitude == default_settings().max_magnitude
    assert SweptOptions().max_cells == limit("swept_max_cells").default
    fields = {f.name for f in dataclasses.fields(ExactOptions)}
    assert {"pair_time_limit_s", "max_total_nodes", "progress_every"} <= fields


@pytest.mark.parametrize(
    ("build", "field", "message"),
    [
        (lambda: VerifyOptions(tolerance_m=0.0), "tolerance_m", "expected a positive number"),
        (lambda: VerifyOptions(max_nodes=0), "max_nodes", "expected an integer >= 1"),
        (lambda: VerifyOptions(time_limit_s=-1.0), "time_limit_s", "number of seconds"),
        (lambda: ExactOptions(workers=257), "workers", "an integer from 1 to 256"),
        (lambda: ExactOptions(max_total_nodes=0), "max_total_nodes", "an integer >= 1"),
    ],
)
def test_option_dataclasses_validate_by_the_table(build, field, message):
    with pytest.raises(InputError) as exc:
        build()
    assert exc.value.field == field and message in exc.value.message


def test_check_applies_the_servers_bounds_naming_the_field():
    entry = limit("tolerance_m")
    assert entry.check(1e-6, at_least=1e-9) == 1e-6
    with pytest.raises(InputError) as exc:
        entry.check(1e-300, "tolerance_m", at_least=1e-9)
    assert exc.value.message == "= 1e-300 is below this server's minimum 1e-09 m"
    with pytest.raises(InputError) as exc:
        limit("span_max_nodes").check(10**9, "--max-nodes", at_most=200_000)
    assert exc.value.field == "--max-nodes" and "at most 200000 allowed" in exc.value.message
    assert limit("span_max_nodes").check(3.0) == 3  # an integral float is an integer
    with pytest.raises(InputError):
        limit("span_max_nodes").check(True)


def test_changed_table_reaches_the_generated_table():
    changed = tuple(
        dataclasses.replace(e, default=7) if e.name == "max_samples" else e for e in LIMITS
    )
    table = markdown_table(changed)
    assert "| `max_samples` | `CABLESPAN_MAX_SAMPLES` | 7 |" in table
    assert "| `max_samples` | `CABLESPAN_MAX_SAMPLES` | 7 |" not in markdown_table()


# ------------------------------------------------------------------ one limit, every edge

# Changes ONE entry of the table (max_samples: 15 -> 7) before anything derived from
# it is imported, then prints what every edge makes of it: the command line's --help
# and its refusal, an HTTP 422 from a real app, the published OpenAPI and the docs.
CHANGED_TABLE = r"""
import contextlib, dataclasses, io, json, sys
from cablespan.geometry import limits

entry = dataclasses.replace(limits.limit("max_samples"), default=int(sys.argv[1]))
limits.LIMITS = tuple(entry if e.name == entry.name else e for e in limits.LIMITS)
limits.BY_NAME[entry.name] = entry
limits.SETTINGS = tuple(e for e in limits.LIMITS if e.setting)

from cablespan.service.cli import build_parser, main
from cablespan.service.http.app import create_app
from cablespan.service.http.openapi_export import openapi_text
from cablespan.service.settings import Settings
from fastapi.testclient import TestClient

spans = build_parser()._subparsers._group_actions[0].choices["spans"]
err = io.StringIO()
with contextlib.redirect_stderr(err):
    code = main(["spans", "--method", "sampled", "--samples", "8"])
client = TestClient(create_app(Settings()))
response = client.post("/v1/spans", json={"method": "sampled", "samples": 8})
schemas = json.loads(openapi_text())["components"]["schemas"]
print(json.dumps({
    "help": spans.format_help(),
    "cli": [code, err.getvalue()],
    "http": [response.status_code, response.json()],
    "openapi": [schemas[m]["properties"]["samples"]["maximum"] for m in
                ("SpansRequest", "VerifyRequest", "VerificationRequest")],
    "docs": limits.markdown_table(limits.LIMITS),
}))
"""


def _with_max_samples(value: int, tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CABLESPAN_")} | {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(tmp_path / "data"),
    }
    done = subprocess.run(
        [sys.executable, "-c", CHANGED_TABLE, str(value)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.slow
def test_one_changed_limit_reaches_the_cli_http_openapi_and_docs(tmp_path):
    from cablespan.service.cli import build_parser
    from cablespan.service.http.openapi_export import openapi_text

    changed = _with_max_samples(7, tmp_path)
    # the command line: its --help, and its refusal (exit 2, one line naming the option)
    spans = build_parser()._subparsers._group_actions[0].choices["spans"]
    assert "(default 9; at most 7)" in " ".join(changed["help"].split())
    assert "(default 9; at most 15)" in " ".join(spans.format_help().split())
    assert changed["cli"] == [
        2,
        "cablespan: error: --samples: = 8 is above this server's maximum 7\n",
    ]
    # HTTP: a 422 naming the field, from a real app
    status, problem = changed["http"]
    assert status == 422
    assert problem["errors"][0]["loc"] == ["body", "samples"]
    assert problem["errors"][0]["msg"] == "= 8 is above this server's maximum 7"
    # the published OpenAPI document, for every request that takes samples
    assert changed["openapi"] == [7, 7, 7]
    schemas = json.loads(openapi_text())["components"]["schemas"]
    assert schemas["SpansRequest"]["properties"]["samples"]["maximum"] == 15
    # the docs table
    assert "| `max_samples` | `CABLESPAN_MAX_SAMPLES` | 7 |" in changed["docs"]
    assert "| `max_samples` | `CABLESPAN_MAX_SAMPLES` | 15 |" in markdown_table()
    assert changed["docs"].replace("| 7 |", "| 15 |", 1) == markdown_table()


# ------------------------------------------------------------------ same caps, every edge

URDF_FAR = """<robot name="far">
  <link name="base"/>
  <link name="arm">
    <collision>
      <origin xyz="0 0 -0.1"/>
      <geometry><box size="0.05 0.05 0.05"/></geometry>
    </collision>
  </link>
  <joint name="swing" type="revolute">
    <parent link="base"/><child link="arm"/>
    <origin xyz="0 0 -500"/><axis xyz="0 0 1"/><limit lower="0" upper="1"/>
  </joint>
</robot>
"""
DEVICE_FAR = {
    "name": "far",
    "units": "m",
    "links": [
        {
            "name": "arm",
            "mesh": {
                "vertices": [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]],
                "triangles": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            },
        }
    ],
    "joints": [
        {
            "name": "swing",
            "type": "revolute",
            "child": "arm",
            "origin": {"xyz": [0, 0, -500], "rpy_deg": [0, 0, 0]},
            "axis": [0, 0, 1],
            "range_deg": [0, 60],
        }
    ],
}


@pytest.fixture
def magnitude_100(monkeypatch):
    """The command line's settings with CABLESPAN_MAX_MAGNITUDE=100."""
    monkeypatch.setenv("CABLESPAN_MAX_MAGNITUDE", "100")
    get_settings.cache_clear()
    yield
    monkeypatch.delenv("CABLESPAN_MAX_MAGNITUDE")
    get_settings.cache_clear()


def test_urdf_device_gets_the_servers_magnitude_cap():
    limits_100 = device_limits(Settings(max_magnitude=100.0))
    device = parse_urdf_device(URDF_FAR, None, device_limits(Settings())).device
    assert [j.name for j in device.joints][-1] == "swing"  # within the shipped cap
    with pytest.raises(InputError) as exc:
        parse_urdf_device(URDF_FAR, None, limits_100)
    assert exc.value.field == "urdf/robot/joint[@name='swing']/origin/@xyz[2]"
    assert "100" in exc.value.message


def test_cli_refuses_a_urdf_and_a_json_device_over_the_magnitude_cap(
    tmp_path, capsys, magnitude_100
):
    (tmp_path / "far.urdf").write_text(URDF_FAR, encoding="utf-8")
    (tmp_path / "far.json").write_text(json.dumps(DEVICE_FAR), encoding="utf-8")
    for name, field in (
        ("far.urdf", "/robot/joint[@name='swing']/origin/@xyz"),
        ("far.json", "device.joints[0].origin.xyz"),
    ):
        code = main(["verify", "--device", str(tmp_path / name)])
        out, err = capsys.readouterr()
        assert (code, out) == (2, ""), err
        assert err.startswith("cablespan: error: ") and err.count("\n") == 1
        assert field in err and "100" in err, err


def test_http_refuses_a_urdf_and_a_json_device_over_the_magnitude_cap():
    client = TestClient(create_app(Settings(auth="off", max_magnitude=100.0)))
    response = client.post("/v1/verify", json={"devices": [DEVICE_FAR]})
    assert response.status_code == 422, response.text
    assert response.json()["errors"][0]["loc"][:3] == ["body", "devices", 0]
    assert "devices[0].joints[0].origin.xyz" in response.json()["detail"]
    files = {"urdf": ("far.urdf", URDF_FAR.encode())}
    response = client.post("/v1/verify", data={"request": "{}"}, files=files)
    assert response.status_code == 422, response.text
    assert "/robot/joint[@name='swing']/origin/@xyz" in response.json()["detail"]


def test_same_tolerance_range_on_every_edge(capsys):
    """tolerance_m below the server's min_tolerance_m: refused by /v1/spans,
    /v1/verify, /v1/verifications and both commands, with the same message; the
    bound published for each request is the same."""
    settings = Settings(auth="off")
    client = TestClient(create_app(settings))
    expected = "= 1e-300 is below this server's minimum 1e-09 m"
    for path, body in (
        ("/v1/spans", {}),
        ("/v1/verify", {"devices": [DEVICE_FAR]}),
        ("/v1/verifications", {"devices": [DEVICE_FAR]}),
    ):
        response = client.post(path, json={**body, "tolerance_m": 1e-300})
        assert response.status_code == 422, (path, response.text)
        error = response.json()["errors"][0]
        assert (error["loc"], error["msg"]) == (["body", "tolerance_m"], expected), path
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for model in ("SpansRequest", "VerifyRequest", "VerificationRequest"):
        assert schemas[model]["properties"]["tolerance_m"]["minimum"] == settings.min_tolerance_m
    for command in (["spans"], ["verify"]):
        code = main([*command, "--tolerance", "1e-300"])
        out, err = capsys.readouterr()
        assert (code, out) == (2, "")
        assert err == f"cablespan: error: --tolerance: {expected}\n"


def test_cli_applies_the_servers_caps(capsys):
    """The caps a server applies to a request, the command line applies to its options,
    from the same settings."""
    settings = get_settings()
    cases = [
        (["verify", "--max-nodes", str(settings.max_nodes + 1)], "--max-nodes"),
        (["verify", "--exact-max-nodes", str(settings.max_nodes + 1)], "--exact-max-nodes"),
        (["verify", "--time-limit", str(settings.max_time_limit_s + 1)], "--time-limit"),
        (["verify", "--max-triangles", str(settings.max_triangles + 1)], "--max-triangles"),
        (["verify", "--resolution-deg", "0.01"], "--resolution-deg"),
        (["spans", "--method", "sampled", "--samples", "16"], "--samples"),
    ]
    for argv, option in cases:
        code = main(argv)
        out, err = capsys.readouterr()
        assert (code, out) == (2, ""), argv
        assert err.startswith(f"cablespan: error: {option}: "), err


def test_bounds_narrow_the_entrys_range_by_the_servers():
    assert limit("samples").bounds() == {"ge": 1, "le": 40}
    assert limit("samples").bounds(at_most=15) == {"ge": 1, "le": 15}
    assert limit("tolerance_m").bounds() == {"gt": 0}
    assert limit("tolerance_m").bounds(at_least=1e-9) == {"ge": 1e-9}
    assert limit("time_limit_s").bounds(at_most=120.0) == {"gt": 0, "le": 120.0}


SCHEMA_WORDS = {"ge": "minimum", "gt": "exclusiveMinimum", "le": "maximum"}


def test_every_request_field_of_the_table_has_its_default_and_range_in_openapi():
    settings = Settings(max_nodes=1234, min_tolerance_m=1e-7, max_samples=11)
    schemas = create_app(settings).openapi()["components"]["schemas"]
    requests = {
        "SpansRequest": {"samples", "span_tolerance_m"},
        "VerifyRequest": {e.name for e in limits.OPTIONS} - {"span_tolerance_m"},
        "VerificationRequest": {e.name for e in limits.OPTIONS} - {"span_tolerance_m"},
    }
    checked = set()
    for model, names in requests.items():
        properties = schemas[model]["properties"]
        for entry in (limit(name) for name in names):
            if entry.key not in properties:
                continue  # library only, or a command-line option only
            schema = properties[entry.key]
            at_least = getattr(settings, entry.at_least) if entry.at_least else None
            at_most = getattr(settings, entry.at_most) if entry.at_most else None
            expected = {SCHEMA_WORDS[k]: v for k, v in entry.bounds(at_least, at_most).items()}
            assert {k: schema[k] for k in SCHEMA_WORDS.values() if k in schema} == expected, (
                model,
                entry.name,
            )
            if entry.default is not None:
                assert schema["default"] == entry.default, (model, entry.name)
            checked.add(entry.name)
    assert {"samples", "span_tolerance_m", "tolerance_m", "span_max_nodes"} <= checked
    assert {"exact_max_nodes", "time_limit_s", "request_max_triangles"} <= checked
    assert len(checked) == 12, sorted(checked)
