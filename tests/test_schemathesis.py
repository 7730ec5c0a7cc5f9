"""Schemathesis against the app: the published schema and the server agree.

Bounded and derandomized (hypothesis profile of conftest.py, `MAX_EXAMPLES` per
operation and generation mode). Every response must be no 5xx and conform to the
schema (status code, content type, body). Negative data (violating the schema)
must be rejected with a 4xx. Positive data must be accepted: 200, or a 422
``budget-exceeded`` (the input is valid but needs more work than one request may
take, documented in the schema). The nested robot, workspace and device documents
are published as plain objects and validated by the geometry parsers (their rules,
such as min <= max or the joint tree, are beyond JSON Schema): positive cases get
known-good documents there, so that positive acceptance tests the options, where
the schema and the server used to disagree (samples <= 40 published, 15 enforced).

The app runs with small caps (`SETTINGS`): the schema it publishes bounds every
request to a fast one.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
import schemathesis
from edge_cases import SMALL_ROBOT, SMALL_WORKSPACE, device
from hypothesis import HealthCheck, given
from hypothesis import settings as hypothesis_settings
from schemathesis.checks import not_a_server_error
from schemathesis.generation.modes import GenerationMode
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    negative_data_rejection,
    response_schema_conformance,
    status_code_conformance,
)

from service.http.app import create_app
from service.settings import Settings

warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")

MAX_EXAMPLES = 30
SETTINGS = Settings(
    max_samples=4,
    max_nodes=500,
    max_time_limit_s=1.0,
    spans_time_limit_s=1.0,
    max_devices=2,
    enclosure_max_nodes=100_000,
    max_triangles=1000,
)
APP = create_app(SETTINGS)
SCHEMA = schemathesis.openapi.from_asgi("/openapi.json", APP)
CONFORMANCE = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]
CASPR = Path(__file__).parent / "data" / "caspr"
CASPR_CABLES = (CASPR / "CoGiRo_cables.xml").read_bytes()
CASPR_BODIES = (CASPR / "CoGiRo_bodies.xml").read_bytes()
OPERATIONS = [("/healthz", "GET"), ("/v1/spans", "POST"), ("/v1/verify", "POST")]


def known_good(body: object, media_type: str) -> object:
    """A positive body with its nested documents replaced by valid ones (for a
    multipart body: its ``request`` field, a VerifyRequest JSON text)."""
    if not isinstance(body, dict):
        return body
    body = dict(body)
    if media_type.startswith("multipart/") and "cables" in body:  # CASPR spans upload
        request = json.dumps({"method": "sampled", "samples": 2})
        return {"request": request, "cables": CASPR_CABLES, "bodies": CASPR_BODIES}
    if media_type.startswith("multipart/"):
        body["request"] = json.dumps({"devices": [device()]})
        return body
    # A stored robot id that this test never created is a 404 (test_api_store.py).
    body.pop("robot_id", None)
    if body.get("robot") is not None:  # a robot without a workspace of its own needs one
        body["robot"] = {**SMALL_ROBOT, "default_workspace": SMALL_WORKSPACE}
    if body.get("workspace") is not None:
        body["workspace"] = SMALL_WORKSPACE
    if "devices" in body:
        body["devices"] = [device() for _ in body["devices"]]
        # The one option that depends on the documents: the tetrahedron has 4 triangles.
        body["max_triangles"] = max(body.get("max_triangles", 4), 4)
    return body


def _run(path: str, method: str, mode: GenerationMode) -> dict[int, int]:
    operation = SCHEMA[path][method]
    statuses: dict[int, int] = {}

    @hypothesis_settings(
        max_examples=MAX_EXAMPLES,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(case=operation.as_strategy(generation_mode=mode))
    def check(case) -> None:
        if mode is GenerationMode.POSITIVE and case.body is not None:
            case.body = known_good(case.body, case.media_type or "")
        response = case.call()
        statuses[response.status_code] = statuses.get(response.status_code, 0) + 1
        extra = [negative_data_rejection] if mode is GenerationMode.NEGATIVE else []
        case.validate_response(response, checks=CONFORMANCE + extra)
        if mode is GenerationMode.POSITIVE:
            problem = response.json() if response.status_code != 200 else {}
            assert response.status_code == 200 or problem.get("type", "").endswith(
                "/budget-exceeded"
            ), (case.body, response.status_code, response.text[:500])

    check()
    return statuses


@pytest.mark.parametrize(("path", "method"), OPERATIONS)
def test_positive_data_is_accepted_and_conforms(path, method):
    statuses = _run(path, method, GenerationMode.POSITIVE)
    assert statuses.get(200, 0) >= 1, statuses


@pytest.mark.parametrize(("path", "method"), OPERATIONS[1:])
def test_negative_data_is_rejected_and_conforms(path, method):
    statuses = _run(path, method, GenerationMode.NEGATIVE)
    # negative_data_rejection decides which cases really violate the schema (a case
    # without a body, where none is required, is no violation); most are refused.
    assert statuses.get(422, 0) > sum(statuses.values()) // 2, statuses
    assert all(status < 500 for status in statuses), statuses
