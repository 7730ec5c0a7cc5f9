"""Schemathesis against the app: the published schema and the server agree, on every
operation the schema publishes.

Bounded and derandomized (`EXAMPLES` per operation and generation mode). Every
response must be no 5xx and conform to the schema (status code, content type,
body). Negative data (violating the schema) must be rejected with a 4xx
(``negative_data_rejection``). Positive data must be accepted
(``positive_data_acceptance``: 2xx, or 404 for an id that does not exist), or be a
422 ``budget-exceeded`` (the input is valid but needs more work than one request
may take, documented in the schema).

What JSON Schema cannot say is given, not generated, in positive cases:

- The nested robot, workspace and device documents (and the robot and device
  bodies of ``POST /v1/robots`` and ``POST /v1/devices``) are validated by the
  geometry parsers, whose rules (min <= max, unique cable names, the joint tree, a
  closed mesh) are beyond JSON Schema: positive cases get known-good documents
  there, so that positive acceptance tests the options, where the schema and the
  server used to disagree (samples <= 40 published, 15 enforced).
- Cursors: a list's ``cursor`` is opaque (only a page's ``next_cursor`` is one), so
  positive cases ask for the first page.
- Ids: half of the positive cases of an operation with an id in its path use the
  id of a resource that exists (`stored`), so that the 200 answers of the stored
  resources are checked against their schemas too, the other half a generated id
  (404). A mesh export of a stored span set names one of its cables, or none, and a
  GLB export no unit (GLB is in metres; JSON Schema cannot tie `units` to `format`).

The app runs with small caps (`SETTINGS`) and one worker process: the schema it
publishes bounds every request to a fast one. A second app with authentication on
checks that every ``/v1`` operation answers a documented 401 without a key.
"""

from __future__ import annotations

import collections
import itertools
import json
import time
import warnings
from pathlib import Path
from typing import Any

import pytest
import schemathesis
from cablespan.service.documents import default_robot_dict
from cablespan.service.http.app import ROUTERS, create_app
from cablespan.service.settings import Settings
from hypothesis import HealthCheck, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st
from schemathesis.checks import not_a_server_error
from schemathesis.core.parameters import ParameterLocation
from schemathesis.generation.modes import GenerationMode
from schemathesis.python.asgi import get_client
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    ensure_resource_availability,
    negative_data_rejection,
    positive_data_acceptance,
    response_schema_conformance,
    status_code_conformance,
    use_after_free,
)
from support.edge_cases import SMALL_ROBOT, SMALL_WORKSPACE, device

pytestmark = pytest.mark.service

warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")

CASPR = Path(__file__).resolve().parent / "data" / "caspr"
EXAMPLES = 12  # per operation and generation mode
SETTINGS = Settings(
    max_samples=4,
    max_nodes=500,
    max_time_limit_s=1.0,
    spans_time_limit_s=1.0,
    max_devices=2,
    enclosure_max_nodes=100_000,
    max_triangles=1000,
    workers=1,
    inline_wait_s=10.0,  # a verification of the small documents answers 201, not 202
    log_level="warning",
    max_concurrent_studies=1000,  # every positive POST /v1/studies starts one
    tenant_requests_per_s=1e6,  # one tenant sends every case: the rate is tested elsewhere
    tenant_request_burst=1_000_000,
)
APP = create_app(SETTINGS)
# The document /openapi.json serves, loaded without a request: a request would start the
# app's lifespan (its worker processes) at import, that is while pytest only collects.
SCHEMA = schemathesis.openapi.from_dict(json.loads(json.dumps(APP.openapi())))
SCHEMA.app, SCHEMA.location = APP, "/openapi.json"  # the cases call the app in-process
# The app runs with authentication off (the tenant local): no Authorization header is
# generated for the bearer scheme, whose made-up tokens mean nothing here and whose
# absence schemathesis would count as negative data (tests/test_keys.py has the keys).
SCHEMA.config.generation.update(with_security_parameters=False)
OPERATIONS = {op.label: op for op in (result.ok() for result in SCHEMA.get_all_operations())}
CONFORMANCE = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]
BASE = "http://testserver"  # the host schemathesis's ASGI client sends


@pytest.fixture(scope="module")
def stored() -> dict[str, Any]:
    """Ids of one stored resource of each kind (path parameter name -> id), created
    through the app once its worker is ready."""
    with get_client(APP) as client:  # starts the app's lifespan (its worker), kept after
        return _create_resources(client)


def _wait_ready(client: Any) -> None:
    """Until /readyz is 200: 503 while the worker starts (or restarts, after a task
    that overran its time limit was stopped)."""
    deadline = time.monotonic() + 120
    while client.get(f"{BASE}/readyz").status_code != 200:
        assert time.monotonic() < deadline, "the worker never became ready"
        time.sleep(0.1)


def _create_resources(client: Any) -> dict[str, Any]:
    _wait_ready(client)
    robot = client.post(f"{BASE}/v1/robots", json=ROBOT)
    dev = client.post(f"{BASE}/v1/devices", json=device())
    assert (robot.status_code, dev.status_code) == (201, 201), (robot.text, dev.text)
    spans = client.post(
        f"{BASE}/v1/spans", json={"robot_id": robot.json()["id"], "workspace": SMALL_WORKSPACE}
    )
    assert spans.status_code == 200, spans.text
    body = {"robot_id": robot.json()["id"], "device_ids": [dev.json()["id"]]}
    verification = client.post(
        f"{BASE}/v1/verifications", json={**body, "workspace": SMALL_WORKSPACE}
    )
    assert verification.status_code == 201, verification.text
    study = client.post(f"{BASE}/v1/studies", json=STUDY)
    assert study.status_code == 202, study.text
    deadline = time.monotonic() + 120
    while client.get(f"{BASE}/v1/studies/{study.json()['id']}").json()["points_done"] < 2:
        assert time.monotonic() < deadline, "the study never finished"
        time.sleep(0.1)
    return {
        "study_id": study.json()["id"],
        "index": 0,
        "robot_id": robot.json()["id"],
        "device_id": dev.json()["id"],
        "span_id": spans.json()["id"],
        "verification_id": verification.json()["id"],
        "job_id": verification.json()["job_id"],
        "cables": [c["name"] for c in SMALL_ROBOT["cables"]],
    }


# The small robot with a workspace of its own (a robot without one needs `workspace`).
ROBOT = {**SMALL_ROBOT, "default_workspace": SMALL_WORKSPACE}
# A study of two points on the small documents (docs/studies.md §1).
STUDY = {
    "base": {"robot": ROBOT, "devices": [device()], "max_triangles": 4},
    "parameters": [{"path": "safety_margin_m", "values": [0.0, 0.01]}],
    "sampler": {"kind": "grid"},
}
CASPR_CABLES = (CASPR / "CoGiRo_cables.xml").read_bytes()
# A path inside SMALL_WORKSPACE, as a trajectory document and as a CASPR file.
TRAJECTORY = {
    "interpolation": {"position": "linear", "orientation": "slerp"},
    "waypoints": [
        {"time_s": 0.0, "position": [0.0, 0.0, 1.1]},
        {"time_s": 1.0, "position": [0.1, 0.0, 1.1], "angles_deg": [2.0, 0.0, 0.0]},
    ],
}
CASPR_TRAJECTORY = (
    '<trajectories><joint_trajectories><linear_spline_trajectory id="t" '
    'time_definition="relative" time_step="0.01"><points>'
    "<point><q>0 0 1.1 0 0 0</q></point>"
    '<point time="1.0"><q>0.1 0 1.1 0.03 0 0</q></point>'
    "</points></linear_spline_trajectory></joint_trajectories></trajectories>"
)
CASPR_BODIES = (CASPR / "CoGiRo_bodies.xml").read_bytes()
# A closed, outward-oriented tetrahedron (metres): an obstacle mesh or a platform body.
TETRAHEDRON = {
    "vertices": [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]],
    "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
}
PRIMITIVES = {
    "boxes": [{"name": "floor", "center": [0.0, 0.0, -0.5], "half_size": [8.0, 8.0, 0.5]}],
}
ENVIRONMENT = {**PRIMITIVES, "meshes": [{"name": "fixture", **TETRAHEDRON}]}
PLATFORM_BODY = {"name": "body", **TETRAHEDRON}
# A URDF device of one box link, without meshes (a multipart ``urdf`` part).
BOX_URDF = (
    b'<robot name="box"><link name="tip"><collision><origin xyz="0 0 -0.2"/><geometry>'
    b'<box size="0.05 0.05 0.05"/></geometry></collision></link></robot>'
)


def known_good(case: Any, stored: dict[str, Any]) -> None:
    """Give a positive case the values JSON Schema cannot describe (module docstring)."""
    label = case.operation.label
    if case.query and "cursor" in case.query:
        # A cursor is opaque: only a page's next_cursor is one (another is a 422, as
        # a generated id is a 404); positive cases start at the first page.
        del case.query["cursor"]
    body, media = case.body, case.media_type or ""
    if isinstance(body, dict):
        body = dict(body)
        if label == "POST /v1/robots":
            if media.startswith("multipart/"):
                body = {"cables": (CASPR / "CoGiRo_cables.xml").read_bytes()}
                if "bodies" in case.body:
                    body["bodies"] = (CASPR / "CoGiRo_bodies.xml").read_bytes()
            else:
                body = dict(ROBOT)
        elif label == "POST /v1/studies":
            body = {"study": json.dumps(STUDY)} if media.startswith("multipart/") else dict(STUDY)
        elif label == "POST /v1/devices":
            body = {"device": json.dumps(device())} if media.startswith("multipart/") else device()
        elif media.startswith("multipart/") and label == "POST /v1/trajectory":
            # the device as a URDF part (one fixed link), else inline, on a known path
            if "urdf" in body:
                request = {"trajectory": TRAJECTORY}
                body = {"request": json.dumps(request), "urdf": BOX_URDF}
            else:
                body = {"request": json.dumps({"trajectory": TRAJECTORY, "device": device()})}
        elif media.startswith("multipart/") and "cables" in body:  # a CASPR robot upload
            request = json.dumps({"method": "sampled", "samples": 2})
            body = {"request": request, "cables": CASPR_CABLES, "bodies": CASPR_BODIES}
        elif media.startswith("multipart/"):
            body["request"] = json.dumps({"devices": [device()]})
        else:
            # A generated robot id does not exist (404): the stored robot's does.
            if "robot_id" in body:
                body["robot_id"] = stored["robot_id"]
            if body.get("robot") is not None:  # a robot without a workspace needs one
                body["robot"] = ROBOT
            if body.get("workspace") is not None:
                body["workspace"] = SMALL_WORKSPACE
            if "devices" in body:
                body["devices"] = [device() for _ in body["devices"]]
                # The one option that depends on the documents: the tetrahedron has 4.
                body["max_triangles"] = max(body.get("max_triangles", 4), 4)
            if "device_ids" in body:
                body["device_ids"] = [stored["device_id"] for _ in body["device_ids"]]
            # Names of this verification's cables and links (the tetrahedron's "tip").
            given = body.get("robot") is not None or "robot_id" in body
            robot = ROBOT if given else default_robot_dict()
            if body.get("paving_pairs"):
                cable = robot["cables"][0]["name"]
                body["paving_pairs"] = [[str(cable), "tip"] for _ in body["paving_pairs"]]
            if body.get("admissible_links"):
                body["admissible_links"] = ["tip" for _ in body["admissible_links"]]
            # Task ranges name moving joints, of which the tetrahedron has none.
            body.pop("joint_ranges", None)
            body.pop("joint_locks", None)
            # A solid obstacle mesh or platform body must be closed and oriented, a
            # parser's rule beyond JSON Schema: known-good ones (the device's links of an
            # interference check are the tetrahedron's, as in a verification).
            if body.get("environment") is not None:  # primitives: a trajectory's stay quick
                trajectory = label == "POST /v1/trajectory"
                body["environment"] = PRIMITIVES if trajectory else ENVIRONMENT
            if body.get("platform_body") is not None:
                body["platform_body"] = PLATFORM_BODY
            if label == "POST /v1/interference":  # one device, inline or stored
                if "device_id" in body:
                    body["device_id"] = stored["device_id"]
                    body.pop("device", None)
                elif body.get("device") is not None:
                    body["device"] = device()
                if "device_id" in body or body.get("device") is not None:
                    body["environment"] = ENVIRONMENT  # a device is checked against it
            if label == "POST /v1/trajectory":
                # Times that increase and keyframes of the device's joints are the
                # parsers' rules: a known-good path, and the tetrahedron (no joints).
                if "trajectory" in body:
                    body["trajectory"] = TRAJECTORY
                if "caspr_trajectory" in body:
                    body["caspr_trajectory"] = {"xml": CASPR_TRAJECTORY}
                if "device_id" in body:
                    body["device_id"] = stored["device_id"]
                elif "device" in body or body.get("cable_link", True):
                    body["device"] = device()
        case.body = body


def use_stored_ids(case: Any, stored: dict[str, Any]) -> None:
    """Ids of stored resources; a DELETE gets a resource of its own, made for it, so
    that the stored ones stay for the operations tested after it."""
    fresh = _fresh(case.operation.label) if case.method.upper() == "DELETE" else {}
    for name in list(case.path_parameters or {}):
        case.path_parameters[name] = fresh.get(name, stored[name])
    mesh = case.operation.label == "GET /v1/spans/{span_id}/mesh"
    if mesh and case.query and case.query.get("cable") is not None:
        case.query["cable"] = stored["cables"][len(str(case.query["cable"])) % 2]
    if mesh and case.query and case.query.get("format", "glb") == "glb":
        case.query.pop("units", None)  # GLB is in metres (glTF): another unit is a 422


def _fresh(label: str) -> dict[str, Any]:
    """A new resource for a DELETE to remove (path parameter name -> id)."""
    with get_client(APP) as client:
        if label == "DELETE /v1/verifications/{verification_id}":
            body = {"robot": ROBOT, "devices": [device()], "method": "sampled", "samples": 2}
            made = client.post(f"{BASE}/v1/verifications", json=body)
            assert made.status_code in (201, 202), made.text
            return {"verification_id": made.json()["id"]}
        if label == "DELETE /v1/studies/{study_id}":
            made = client.post(f"{BASE}/v1/studies", json=STUDY)
            assert made.status_code == 202, made.text
            return {"study_id": made.json()["id"]}
    return {}


def _budget_exceeded(response: Any) -> bool:
    if response.status_code != 422:
        return False
    return response.json().get("type", "").endswith("/budget-exceeded")


def _run(label: str, mode: GenerationMode, stored: dict[str, Any]) -> dict[int, int]:
    operation = OPERATIONS[label]
    statuses: dict[int, int] = {}
    has_ids = bool(operation.path_parameters)
    if label == "GET /readyz":
        with get_client(APP) as client:
            _wait_ready(client)
    keys = itertools.count()

    @hypothesis_settings(
        max_examples=EXAMPLES,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(case=operation.as_strategy(generation_mode=mode), stored_id=st.booleans())
    def check(case, stored_id) -> None:
        if case.headers and "Idempotency-Key" in case.headers:
            # One key is one request: sent again with another body it is a 422 by
            # design (tests/test_replicas.py), so each generated case has its own.
            case.headers["Idempotency-Key"] = f"{mode.name}-{label}-{next(keys)}".replace(" ", "_")
        if mode is GenerationMode.POSITIVE:
            known_good(case, stored)
            if has_ids and stored_id:
                use_stored_ids(case, stored)
        # Well beyond the inline wait: a verification that runs longer answers 202 then,
        # and the client must not give up first (it did when both were 10 s).
        response = case.call(timeout=SETTINGS.inline_wait_s + 50)
        # A case negative by its headers alone is negative by its Idempotency-Key,
        # replaced above by a valid one: no longer negative, it is not counted.
        negative = {
            location
            for location, info in (case.meta.components if case.meta else {}).items()
            if info.mode is GenerationMode.NEGATIVE
        }
        if mode is GenerationMode.POSITIVE or negative - {ParameterLocation.HEADER}:
            statuses[response.status_code] = statuses.get(response.status_code, 0) + 1
        if mode is GenerationMode.NEGATIVE:
            extra = [negative_data_rejection]
        else:
            extra = [] if _budget_exceeded(response) else [positive_data_acceptance]
        case.validate_response(response, checks=CONFORMANCE + extra)

    check()
    return statuses


# Operations with something to violate: a body or a query parameter (a generated path
# parameter is any string, which the schema allows).
NEGATIVE = [
    label
    for label, op in OPERATIONS.items()
    if op.body or any(p.location == "query" for p in op.iter_parameters())
]


def test_every_route_is_tested():
    """Each route of the app is an operation of the schema, hence run below."""
    routes = {
        f"{method} {route.path}"
        for router in ROUTERS
        for route in router.routes
        if getattr(route, "include_in_schema", False)
        for method in route.methods - {"HEAD"}
    }
    assert routes == set(OPERATIONS), routes ^ set(OPERATIONS)
    assert {
        "GET /v1/robots/{robot_id}",
        "GET /v1/devices/{device_id}",
        "GET /v1/spans/{span_id}",
        "GET /v1/spans/{span_id}/mesh",
        "POST /v1/verifications",
        "GET /v1/verifications/{verification_id}/report.html",
        "GET /v1/jobs/{job_id}",
        "POST /v1/jobs/{job_id}/cancel",
        "DELETE /v1/verifications/{verification_id}",
        "POST /v1/studies/{study_id}/cancel",
        "DELETE /v1/studies/{study_id}",
    } <= set(OPERATIONS)
    assert "POST /v1/verify" in NEGATIVE and "GET /v1/spans/{span_id}/mesh" in NEGATIVE


@pytest.mark.parametrize("label", sorted(OPERATIONS))
def test_positive_data_is_accepted_and_conforms(label, stored):
    statuses = _run(label, GenerationMode.POSITIVE, stored)
    assert any(200 <= status < 300 for status in statuses), statuses


@pytest.mark.parametrize("label", sorted(NEGATIVE))
def test_negative_data_is_rejected_and_conforms(label, stored):
    statuses = _run(label, GenerationMode.NEGATIVE, stored)
    # negative_data_rejection decides which cases really violate the schema (a case
    # without a body, where none is required, is no violation); most are refused.
    assert statuses.get(422, 0) > sum(statuses.values()) // 2, statuses
    assert all(status < 500 for status in statuses), statuses


def test_without_a_key_every_v1_operation_answers_its_documented_401():
    # schemathesis sends a made-up bearer token (the scheme is documented): each case is
    # a failed authentication, throttled (429) after auth_failure_limit of them.
    app = create_app(
        Settings(
            auth="on", workers=1, warm_workers=False, log_level="warning", auth_failure_limit=10**6
        )
    )
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    seen = set()
    for result in schema.get_all_operations():
        operation = result.ok()
        if not operation.path.startswith("/v1/"):
            continue

        @hypothesis_settings(max_examples=2, derandomize=True, deadline=None, database=None)
        @given(case=operation.as_strategy(generation_mode=GenerationMode.POSITIVE))
        def check(case) -> None:
            response = case.call()
            assert response.status_code == 401, (case.operation.label, response.text[:300])
            challenge = response.headers.get("www-authenticate", [""])  # values: lists
            assert challenge[0].lower() == "bearer", (case.operation.label, response.headers)
            case.validate_response(response, checks=CONFORMANCE)

        check()
        seen.add(operation.label)
    assert seen == {label for label in OPERATIONS if " /v1/" in label}


# Stateful runs: sequences of calls along the links schemathesis infers from the
# schema (a created robot's id to GET /v1/robots/{robot_id}, a verification's job_id
# to GET and cancel the job, a study's id to its results, cancel and DELETE ...),
# bounded in sequences and steps (derandomized: the same sequences on every run).
STATEFUL_SEQUENCES = 40
STATEFUL_STEPS = 6
# Besides conformance: a DELETEd resource is 404 afterwards (use_after_free), and one
# just created is there (ensure_resource_availability).
STATEFUL_CHECKS = [*CONFORMANCE, use_after_free, ensure_resource_availability]


def test_stateful_sequences_along_the_links_conform(stored):
    """Zero failures over every sequence; the run must have reached the stored
    resources' reads, a cancel and a DELETE followed by a 404."""
    seen: collections.Counter = collections.Counter()
    keys = itertools.count()
    base = SCHEMA.as_state_machine()

    class Machine(base):  # type: ignore[misc, valid-type]
        def before_call(self, case: Any) -> None:
            if case.headers and "Idempotency-Key" in case.headers:
                case.headers["Idempotency-Key"] = f"stateful-{next(keys)}"
            # Bodies JSON Schema cannot make valid (module docstring) are given, so
            # that the creating calls succeed and the links lead somewhere.
            if case.method.upper() == "POST" and isinstance(case.body, dict):
                known_good(case, stored)

        def after_call(self, response: Any, case: Any) -> None:
            super().after_call(response, case)
            seen[(case.method.upper(), case.path, response.status_code)] += 1

        def validate_response(self, response: Any, case: Any, **kwargs: Any) -> None:
            kwargs.pop("additional_checks", None)
            case.validate_response(
                response,
                checks=STATEFUL_CHECKS,
                transport_kwargs=kwargs or None,
                recorder=self.recorder,
            )

    Machine.run(
        settings=hypothesis_settings(
            max_examples=STATEFUL_SEQUENCES,
            stateful_step_count=STATEFUL_STEPS,
            derandomize=True,
            deadline=None,
            database=None,
            suppress_health_check=list(HealthCheck),
        )
    )
    statuses = {status for (_, _, status) in seen}
    assert all(status < 500 for status in statuses), seen
    assert sum(seen.values()) >= STATEFUL_SEQUENCES, seen
    linked = {(method, path) for (method, path, status) in seen if 200 <= status < 300}
    assert any(path.count("{") for (_, path) in linked), seen  # a link was followed
    assert any(method == "DELETE" for (method, _) in linked), seen  # and a DELETE done
