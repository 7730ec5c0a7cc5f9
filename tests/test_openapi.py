"""openapi/openapi.json is generated from the app and must not go stale."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.service.documents import default_robot_dict
from cablespan.service.formats import RobotDocument
from cablespan.service.http.models import SpansResponse
from cablespan.service.http.openapi_export import openapi_text
from cablespan.service.requests import check_body, request_models
from cablespan.service.settings import default_settings

REPO = Path(__file__).resolve().parents[1]
STORED = REPO / "openapi" / "openapi.json"


def test_stored_openapi_is_up_to_date():
    assert STORED.read_text(encoding="utf-8") == openapi_text(), (
        "openapi/openapi.json is stale: run `make openapi` and commit the result"
    )


def test_export_module_writes_the_same_bytes(tmp_path):
    out = tmp_path / "nested" / "openapi.json"
    subprocess.run(
        [sys.executable, "-m", "cablespan.service.http.openapi_export", str(out)],
        cwd=REPO,
        check=True,
    )
    assert out.read_bytes() == STORED.read_bytes()
    assert out.read_bytes().endswith(b"}\n")


def _refs(node: object) -> list[str]:
    if isinstance(node, dict):
        own = [node["$ref"]] if "$ref" in node else []
        return own + [r for v in node.values() for r in _refs(v)]
    if isinstance(node, list):
        return [r for v in node for r in _refs(v)]
    return []


PROBLEM = {"$ref": "#/components/schemas/ProblemDetails"}


def test_document_describes_both_routes_and_resolves_every_ref():
    doc = json.loads(STORED.read_text(encoding="utf-8"))
    assert {"/healthz", "/v1/spans"} <= set(doc["paths"])
    post = doc["paths"]["/v1/spans"]["post"]
    body_schema = post["requestBody"]["content"]["application/json"]["schema"]
    assert body_schema == {"$ref": "#/components/schemas/SpansRequest"}
    # 500 (a worker crashed), 503 (queue full) and 429: it runs on the worker processes;
    # 409: a request with the same Idempotency-Key still runs; 415: a media type not taken;
    # 401, 403 (a key without the scope verify) and 429 (too many refused keys, the rate)
    # on every protected operation.
    statuses = {"200", "401", "403", "404", "409", "413", "415", "422", "429", "500", "503"}
    assert set(post["responses"]) == statuses
    assert post["security"] == [{"bearer": ["verify"]}]
    assert {"name": "Idempotency-Key", "in": "header"}.items() <= post["parameters"][0].items()
    for status in ("401", "403", "409", "413", "422", "429", "500", "503"):
        content = post["responses"][status]["content"]
        assert content == {"application/problem+json": {"schema": PROBLEM}}, status
    ok = post["responses"]["200"]["content"]["application/json"]["schema"]
    assert ok == {"$ref": "#/components/schemas/StoredSpans"}
    schemas = doc["components"]["schemas"]
    for ref in _refs(doc):
        assert ref.startswith("#/components/schemas/") and ref.split("/")[-1] in schemas
    request = schemas["SpansRequest"]
    assert request["additionalProperties"] is False
    assert set(request["properties"]) == {
        *("robot", "robot_id", "workspace", "method", "samples", "tolerance_m")
    }
    assert request["properties"]["method"]["enum"] == ["certified", "sampled"]
    euler = schemas["RobotDocument"]["properties"]["euler"]
    assert "XYZ" in euler["enum"] and "zyz" in euler["enum"] and len(euler["enum"]) == 24


def test_request_schema_accepts_the_embedded_cogiro():
    cogiro = default_robot_dict()
    spans_request = request_models(default_settings()).spans
    values = check_body(spans_request, {"robot": cogiro, "method": "sampled", "samples": 3})
    # The document as sent (the parser reads it next), the options validated.
    assert values["robot"] == cogiro and values["robot"] is cogiro and values["samples"] == 3
    assert RobotDocument.model_validate(cogiro).default_workspace.orientation.max == [20.0] * 3


@pytest.mark.parametrize(
    ("apex", "method", "case"),
    [
        ([0.0, 5.0, 0.0], "certified", "one_visible"),
        ([0.0, 0.0, 0.0], "certified", "two_visible"),
        ([9.0, 0.0, 0.0], "sampled", "three_visible"),
        ([0.0, 5.0, 9.0], "sampled", "apex_in_box"),
    ],
)
def test_response_schema_matches_the_output(apex, method, case):
    """SpansResponse forbids unknown keys: a field added to SpanSet.to_dict() without
    documenting it fails here."""
    robot = robot_from_dict(
        {"cables": [{"name": "c", "base_anchor": [0.0, 5.0, 9.0], "platform_anchor": apex}]}
    )
    workspace = workspace_from_dict(
        {
            "position": {"min": [-1, -1, 0], "max": [1, 1, 1]},
            "orientation": {"min": [-10, -10, -10], "max": [10, 10, 10]},
        }
    )
    output = compute_spans(robot, workspace, method=method, samples=3).to_dict()
    parsed = SpansResponse.model_validate(output)
    assert parsed.spans[0].case == case
    assert np.isclose(parsed.spans[0].volume, output["spans"][0]["volume"])
