"""A typed client of the cablespan HTTP service (httpx).

    from cablespan.client import Client

    with Client("http://127.0.0.1:8000", api_key="...") as api:
        robot = api.create_robot(json.load(open("robot.json")))
        device = api.create_device(device_document("device.json"))
        result = api.create_verification(robot_id=robot.id, device_ids=[device.id],
                                         mode="exact")
        print(result.report["summary"])

Every resource of the REST contract is a method returning a frozen dataclass (the
JSON as sent is kept in ``raw``). A verification that does not finish within the
server's inline wait is answered 202 with a job: `Client.wait_job` follows it to its
end, polling ``GET /v1/jobs/{id}``, with a progress bar on a terminal (rich), and
cancels the job when interrupted (Ctrl-C). Answers 429 and 503 that carry
``Retry-After`` are retried after that many seconds (up to ``max_retries`` times).
Errors are `ApiError` (problem+json), `RemoteInputError` for 422 (an `InputError`
naming the field), `JobFailed`, `ServiceUnreachable` (transport errors and timeouts),
and `cablespan.geometry.errors.Cancelled` for a cancelled job.
"""

from __future__ import annotations

import base64
import json
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from cablespan.documents_io import (
    default_device_dict,
    default_device_mesh,
    directory_resolver,
    loc_field,
    parse_json,
)
from cablespan.geometry.errors import CablespanError, Cancelled, InputError

# Connect quickly, allow long computations to answer (the server's own limits apply).
DEFAULT_TIMEOUT = httpx.Timeout(connect=5.0, read=180.0, write=60.0, pool=10.0)
DEFAULT_MAX_RETRIES = 5
MAX_RETRY_WAIT_S = 60.0  # a larger Retry-After is waited as this long
POLL_START_S = 0.1  # first poll of a job, then doubling up to POLL_MAX_S
POLL_MAX_S = 1.0
TERMINAL = ("succeeded", "failed", "cancelled")


# ---------------------------------------------------------------------- errors


class ApiError(CablespanError):
    """The service answered with an error (an RFC 9457 problem)."""

    def __init__(self, status: int, problem: Mapping[str, Any]) -> None:
        self.status = status
        self.problem = dict(problem)
        self.slug = str(self.problem.get("type", "")).rsplit("/", 1)[-1]
        detail = self.problem.get("detail") or self.problem.get("title") or ""
        super().__init__(f"HTTP {status} {self.slug}: {detail}".rstrip(": "))


class RemoteInputError(InputError):
    """422 invalid-input: the field and message of the server's problem."""

    def __init__(self, field: str, message: str, problem: Mapping[str, Any]) -> None:
        super().__init__(field, message)
        self.status = 422
        self.problem = dict(problem)


class JobFailed(ApiError):
    """A job ended ``failed``; ``problem`` is its error."""


class ServiceUnreachable(CablespanError):
    """The service could not be reached or did not answer in time (httpx's transport
    errors: connection refused, DNS, timeouts)."""


# ---------------------------------------------------------------------- results


@dataclass(frozen=True)
class Health:
    status: str
    version: str


@dataclass(frozen=True)
class RobotInfo:
    id: str
    name: str
    cables: int
    euler: str
    workspace: dict[str, Any] | None
    created_at: str
    document: dict[str, Any] | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class DeviceInfo:
    id: str
    name: str
    links: list[str]
    joints: list[str]
    triangles: int
    created_at: str
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Spans:
    """A span set (``cablespan spans --json``); ``id`` is null on servers that do not
    store spans."""

    id: str | None
    robot: str
    method: str
    certified: bool
    tolerance_m: float | None
    nodes: int
    poses: int
    spans: list[dict[str, Any]]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class JobProgress:
    pairs_done: int = 0
    pairs_total: int = 0
    nodes: int = 0
    lower_m: float | None = None
    upper_m: float | None = None
    elapsed_s: float = 0.0


@dataclass(frozen=True)
class Job:
    id: str
    status: str
    verification_id: str | None
    progress: JobProgress
    error: dict[str, Any] | None
    created_at: str
    updated_at: str
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def done(self) -> bool:
        return self.status in TERMINAL


@dataclass(frozen=True)
class PairVerdict:
    """One (device, cable, link) result of a verification: its verdict and the
    certified interval [lower_m, upper_m] of the true minimum distance, the margin it
    is judged against and the witness (pose and joint values) where the upper bound is
    attained; ``raw`` holds every field of the JSON result (mode-specific ones too)."""

    device: str
    cable: str
    link: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    witness: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Report:
    """A verification report (``cablespan verify --json``, ``POST /v1/verify``):
    ``mode`` "span" or "exact", the verdict counts, the certified minimum clearance
    over every pair, the results (device-major, then cable, then link) and the notes;
    ``raw`` is the whole JSON."""

    mode: str
    verdicts: dict[str, int]
    min_clearance_m: float
    results: tuple[PairVerdict, ...]
    notes: tuple[str, ...]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Report:
        summary = data["summary"]
        return cls(
            mode=str(data.get("mode", "span")),
            verdicts=dict(summary["verdicts"]),
            min_clearance_m=float(summary["min_clearance_m"]),
            results=tuple(_pair_verdict(r) for r in data["results"]),
            notes=tuple(data.get("notes", ())),
            raw=dict(data),
        )

    def having(self, verdict: str) -> tuple[PairVerdict, ...]:
        """The results with this verdict (``report.having("collision")``)."""
        return tuple(r for r in self.results if r.verdict == verdict)


def _pair_verdict(data: Mapping[str, Any]) -> PairVerdict:
    return PairVerdict(
        device=str(data.get("device", "")),
        cable=str(data["cable"]),
        link=str(data["link"]),
        verdict=str(data["verdict"]),
        lower_m=float(data["lower_m"]),
        upper_m=float(data["upper_m"]),
        margin_m=float(data["margin_m"]),
        witness=dict(data.get("witness") or {}),
        raw=dict(data),
    )


@dataclass(frozen=True)
class InterferencePairVerdict:
    """One pair of an interference check (``POST /v1/interference``): ``check``
    "cable-cable" or "environment", the two names (two cables, or a cable and an
    obstacle), the verdict, the certified [lower_m, upper_m] of the minimum clearance,
    the margin, what the two share (an anchor, then measured beyond ``exit_length_m``)
    and the witness (pose and nearest points, base frame)."""

    check: str
    first: str
    second: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    shared: str
    witness: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class TrajectoryPairVerdict:
    """One pair of a trajectory check (``POST /v1/trajectory``): ``check``
    "cable-link" or "cable-cable", the two names, the verdict, the certified
    [lower_m, upper_m] of the minimum over time, the margin, the witness time
    (``time_s``) and the witness (pose, joints, nearest points, base frame)."""

    check: str
    first: str
    second: str
    verdict: str
    lower_m: float
    upper_m: float
    margin_m: float
    time_s: float
    witness: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class TrajectoryReport:
    """The trajectory report: the overall verdict and every check's pairs."""

    verdict: str
    pairs: tuple[TrajectoryPairVerdict, ...]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TrajectoryReport:
        pairs = tuple(
            TrajectoryPairVerdict(
                check=str(p["check"]),
                first=str(p["first"]),
                second=str(p["second"]),
                verdict=str(p["verdict"]),
                lower_m=float(p["lower_m"]),
                upper_m=float(p["upper_m"]),
                margin_m=float(p["margin_m"]),
                time_s=float((p.get("witness") or {}).get("time_s", float("nan"))),
                witness=dict(p.get("witness") or {}),
                raw=dict(p),
            )
            for check in data["checks"]
            for p in check["pairs"]
        )
        return cls(str(data["verdict"]), pairs, dict(data))


@dataclass(frozen=True)
class InterferenceReport:
    """The interference report: the overall verdict and every check's pairs."""

    verdict: str
    pairs: tuple[InterferencePairVerdict, ...]
    notes: tuple[str, ...]
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> InterferenceReport:
        pairs = tuple(
            InterferencePairVerdict(
                check=str(p["check"]),
                first=str(p["first"]),
                second=str(p["second"]),
                verdict=str(p["verdict"]),
                lower_m=float(p["lower_m"]),
                upper_m=float(p["upper_m"]),
                margin_m=float(p["margin_m"]),
                shared=str(p.get("shared", "")),
                witness=dict(p.get("witness") or {}),
                raw=dict(p),
            )
            for check in data["checks"]
            for p in check["pairs"]
        )
        return cls(str(data["verdict"]), pairs, tuple(data.get("notes", ())), dict(data))

    def having(self, verdict: str) -> tuple[InterferencePairVerdict, ...]:
        """The pairs with this verdict (``report.having("collision")``)."""
        return tuple(p for p in self.pairs if p.verdict == verdict)


@dataclass(frozen=True)
class VerificationResult:
    """A stored verification; ``report`` is the verification JSON once it succeeded."""

    id: str
    status: str
    job_id: str | None
    report: dict[str, Any] | None
    raw: dict[str, Any] = field(default_factory=dict, repr=False)


def _spans(data: dict[str, Any]) -> Spans:
    return Spans(
        id=data.get("id"),
        robot=data["robot"],
        method=data["method"],
        certified=bool(data["certified"]),
        tolerance_m=data.get("tolerance_m"),
        nodes=int(data.get("nodes", 0)),
        poses=int(data.get("poses", 0)),
        spans=data["spans"],
        raw=data,
    )


def _robot(data: dict[str, Any]) -> RobotInfo:
    return RobotInfo(
        id=data["id"],
        name=data["name"],
        cables=int(data["cables"]),
        euler=data.get("euler", ""),
        workspace=data.get("workspace"),
        created_at=data.get("created_at", ""),
        document=data.get("document"),
        raw=data,
    )


def _device(data: dict[str, Any]) -> DeviceInfo:
    return DeviceInfo(
        id=data["id"],
        name=data["name"],
        links=list(data.get("links", [])),
        joints=list(data.get("joints", [])),
        triangles=int(data.get("triangles", 0)),
        created_at=data.get("created_at", ""),
        raw=data,
    )


@dataclass(frozen=True)
class StudyInfo:
    """A design study on the service (docs/studies.md): status and progress."""

    id: str
    name: str
    status: str
    points_done: int
    points_total: int
    error: dict[str, Any] | None
    created_at: str
    updated_at: str

    @property
    def done(self) -> bool:
        return self.status in TERMINAL


def _study(data: dict[str, Any]) -> StudyInfo:
    return StudyInfo(**{k: data.get(k) for k in StudyInfo.__dataclass_fields__})


def _job(data: dict[str, Any]) -> Job:
    p = data.get("progress") or {}
    known = {k: p[k] for k in JobProgress.__dataclass_fields__ if k in p and p[k] is not None}
    return Job(
        id=data["id"],
        status=data["status"],
        verification_id=data.get("verification_id"),
        progress=JobProgress(**known),
        error=data.get("error"),
        created_at=data.get("created_at", ""),
        updated_at=data.get("updated_at", ""),
        raw=data,
    )


def _verification(data: dict[str, Any]) -> VerificationResult:
    return VerificationResult(
        id=data["id"],
        status=data.get("status", ""),
        job_id=data.get("job_id"),
        report=data.get("report"),
        raw=data,
    )


# ---------------------------------------------------------------------- documents


def _inline_meshes(data: dict[str, Any], read: Callable[[dict[str, Any]], bytes]) -> dict:
    """A copy of a device document whose ``file`` meshes are ``data_base64`` (with the
    format taken from the file name when absent), ready for a JSON body."""
    doc = json.loads(json.dumps(data))
    for link in doc.get("links", []):
        mesh = link.get("mesh") if isinstance(link, dict) else None
        if isinstance(mesh, dict) and "file" in mesh:
            raw = read(mesh)
            name = str(mesh.pop("file"))
            if "format" not in mesh and "." in name:
                mesh["format"] = name.rsplit(".", 1)[1].lower()
            mesh["data_base64"] = base64.b64encode(raw).decode("ascii")
    return doc


def device_document(path: str | Path | None = None) -> dict[str, Any]:
    """A device JSON file (None: the embedded stabilizer) as a self-contained document:
    its ``file`` meshes, relative to the file, inlined as base64."""
    if path is None:
        return _inline_meshes(default_device_dict(), lambda spec: default_device_mesh(spec, "mesh"))
    p = Path(path)
    data = parse_json(p.read_text(encoding="utf-8"), str(p))
    resolve = directory_resolver(p.parent)
    if not isinstance(data, dict):
        raise InputError("device", f"expected a JSON object in {p}")
    return _inline_meshes(data, lambda spec: resolve(spec, "device.links[].mesh.file"))


# ---------------------------------------------------------------------- the client


class Client:
    """The cablespan REST API.

    base_url : e.g. ``http://127.0.0.1:8000``; api_key : sent as ``Bearer`` (None when
    the server runs with ``CABLESPAN_AUTH=off``); progress : show a progress bar while
    following a job (None: only when stderr is a terminal).
    """

    def __init__(
        self,
        base_url: str,
        api_key: str | None = None,
        timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
        max_retries: int = DEFAULT_MAX_RETRIES,
        progress: bool | None = None,
        transport: httpx.BaseTransport | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        headers = {"Accept": "application/json", "User-Agent": "cablespan-client"}
        if api_key:
            headers["Authorization"] = f"Bearer {api_key}"
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout, transport=transport
        )
        self.max_retries = max_retries
        self.progress = progress
        self._sleep = sleep
        self.retries = 0  # how many 429/503 answers were retried (for callers and tests)

    # -- plumbing
    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        """One call, retried on 429/503 with ``Retry-After``; raises on any error status."""
        attempt = 0
        while True:
            try:
                response = self._http.request(method, path, **kwargs)
            except httpx.TransportError as exc:
                url = f"{self._http.base_url}{path}"
                raise ServiceUnreachable(f"{method} {url}: {type(exc).__name__}: {exc}") from exc
            retry_after = response.headers.get("Retry-After")
            if (
                response.status_code in (429, 503)
                and retry_after is not None
                and attempt < self.max_retries
            ):
                attempt += 1
                self.retries += 1
                self._sleep(min(_seconds(retry_after), MAX_RETRY_WAIT_S))
                continue
            if response.status_code >= 400:
                raise _error(response)
            return response

    def _json(self, method: str, path: str, **kwargs: Any) -> Any:
        return self.request(method, path, **kwargs).json()

    def pages(self, path: str, page_size: int | None = None) -> Iterator[dict[str, Any]]:
        """Every item of a list operation (``/v1/robots`` ...), page after page: each
        page's ``next`` is followed until the last (null). `page_size`: the ``limit``
        of each page (default: the server's)."""
        params = {} if page_size is None else {"limit": page_size}
        url: str | None = path
        while url is not None:
            page = self._json("GET", url, params=params if url == path else None)
            yield from page["items"]
            url = page.get("next")

    # -- health
    def health(self) -> Health:
        data = self._json("GET", "/healthz")
        return Health(status=data["status"], version=data.get("version", ""))

    # -- robots
    def create_robot(
        self,
        document: Mapping[str, Any] | None = None,
        cables_xml: str | bytes | None = None,
        bodies_xml: str | bytes | None = None,
    ) -> RobotInfo:
        """A robot JSON document, or a CASPR cables XML (and optional bodies XML)."""
        if document is not None:
            return _robot(self._json("POST", "/v1/robots", json=dict(document)))
        if cables_xml is None:
            raise InputError("robot", "give a document or cables_xml")
        files = {"cables": ("cables.xml", _bytes(cables_xml), "application/xml")}
        if bodies_xml is not None:
            files["bodies"] = ("bodies.xml", _bytes(bodies_xml), "application/xml")
        return _robot(self._json("POST", "/v1/robots", files=files))

    def robots(self) -> list[RobotInfo]:
        """Every robot of the tenant, oldest first (all pages)."""
        return [_robot(r) for r in self.pages("/v1/robots")]

    def robot(self, robot_id: str) -> RobotInfo:
        return _robot(self._json("GET", f"/v1/robots/{robot_id}"))

    # -- devices
    def create_device(self, document: Mapping[str, Any]) -> DeviceInfo:
        """A device document with inline or base64 meshes (see `device_document`)."""
        return _device(self._json("POST", "/v1/devices", json=dict(document)))

    def create_device_urdf(self, urdf: str | bytes, meshes: Mapping[str, bytes]) -> DeviceInfo:
        """A URDF and the mesh files it names (by file name)."""
        files = {"urdf": ("robot.urdf", _bytes(urdf), "application/xml")}
        for name, data in meshes.items():
            files[name] = (name, data, "application/octet-stream")
        return _device(self._json("POST", "/v1/devices", files=files))

    def devices(self) -> list[DeviceInfo]:
        """Every device of the tenant, oldest first (all pages)."""
        return [_device(d) for d in self.pages("/v1/devices")]

    def device(self, device_id: str) -> DeviceInfo:
        return _device(self._json("GET", f"/v1/devices/{device_id}"))

    # -- spans
    def compute_spans(self, **body: Any) -> Spans:
        """``POST /v1/spans`` with ``robot`` or ``robot_id``, ``workspace``, ``method``,
        ``samples``, ``tolerance_m`` (every key optional)."""
        return _spans(self._json("POST", "/v1/spans", json=_present(body)))

    def spans(self, spans_id: str) -> Spans:
        return _spans(self._json("GET", f"/v1/spans/{spans_id}"))

    def spans_mesh(
        self, spans_id: str, format: str = "stl", units: str = "m", cable: str | None = None
    ) -> bytes:
        params = _present({"format": format, "units": units, "cable": cable})
        return self.request("GET", f"/v1/spans/{spans_id}/mesh", params=params).content

    # -- one-shot verification
    def verify(self, **body: Any) -> Report:
        """``POST /v1/verify`` (JSON): the verification `Report` (its JSON in ``raw``)."""
        return Report.from_json(self._json("POST", "/v1/verify", json=_present(body)))

    def interference(self, **body: Any) -> InterferenceReport:
        """``POST /v1/interference``: cable–cable (``cable_cable``), cable–environment
        (``environment``, a document of boxes, capsules and meshes), cable–platform
        (``platform_body``, a mesh document), the device's links and the body against the
        environment (``device``: `device_document`, or ``device_id``) and the anchor
        cones (``cones=True``) over the workspace."""
        return InterferenceReport.from_json(
            self._json("POST", "/v1/interference", json=_present(body))
        )

    def trajectory(self, **body: Any) -> TrajectoryReport:
        """``POST /v1/trajectory``: every cable against every device link (``cable_link``)
        and every pair of cables (``cable_cable``) along ``trajectory`` (a document of
        timed poses and joint keyframes), certified between waypoints; with
        ``environment`` every cable, the device's links and the platform's body
        (``platform_body``) against the obstacles, and every cable against the body."""
        return TrajectoryReport.from_json(self._json("POST", "/v1/trajectory", json=_present(body)))

    def interference_html(self, **body: Any) -> str:
        """``POST /v1/interference?format=html``: the HTML report (every pair, the
        non-clear ones highlighted in 3D; its JSON embedded as ``report-data``)."""
        return self._html("/v1/interference", body)

    def trajectory_html(self, **body: Any) -> str:
        """``POST /v1/trajectory?format=html``: the HTML report (every pair with its
        witness time, the non-clear ones highlighted in 3D on the path)."""
        return self._html("/v1/trajectory", body)

    def _html(self, path: str, body: dict[str, Any]) -> str:
        response = self.request(
            "POST",
            path,
            params={"format": "html"},
            json=_present(body),
            headers={"Accept": "text/html"},
        )
        return response.text

    def verify_html(self, **body: Any) -> str:
        """``POST /v1/verify?format=html``: the HTML report of a one-shot verification."""
        response = self.request(
            "POST",
            "/v1/verify",
            params={"format": "html"},
            json=_present(body),
            headers={"Accept": "text/html"},
        )
        return response.text

    def verify_urdf(
        self, urdf: str | bytes, meshes: Mapping[str, bytes], html: bool = False, **body: Any
    ) -> Any:
        """``POST /v1/verify`` (multipart) of a URDF device and the mesh files it names
        (by file name; ``mount`` in ``body`` places its root link): the `Report`, or
        with ``html`` the HTML report."""
        response = self._urdf_form("/v1/verify", urdf, meshes, html, body)
        return response.text if html else Report.from_json(response.json())

    def trajectory_urdf(
        self, urdf: str | bytes, meshes: Mapping[str, bytes], html: bool = False, **body: Any
    ) -> Any:
        """``POST /v1/trajectory`` (multipart) with a URDF device and the mesh files it
        names (by file name; ``mount`` in ``body`` places its root link, as in
        `verify_urdf`) instead of ``device`` / ``device_id``: the `TrajectoryReport`, or
        with ``html`` the HTML report."""
        response = self._urdf_form("/v1/trajectory", urdf, meshes, html, body)
        return response.text if html else TrajectoryReport.from_json(response.json())

    def _urdf_form(
        self,
        path: str,
        urdf: str | bytes,
        meshes: Mapping[str, bytes],
        html: bool,
        body: dict[str, Any],
    ) -> httpx.Response:
        """A route's multipart request: ``request`` (the body's JSON), ``urdf`` and the
        meshes, each part named by its reference."""
        files = {"urdf": ("robot.urdf", _bytes(urdf), "application/xml")}
        for name, data in meshes.items():
            files[name] = (name, data, "application/octet-stream")
        return self.request(
            "POST",
            path,
            params={"format": "html"} if html else None,
            data={"request": json.dumps(_present(body))},
            files=files,
            headers={"Accept": "text/html"} if html else None,
        )

    # -- stored verifications and jobs
    def create_verification(self, wait: bool = True, **body: Any) -> VerificationResult:
        """``POST /v1/verifications``; a 202 is followed to its end when ``wait``."""
        response = self.request("POST", "/v1/verifications", json=_present(body))
        result = _verification(response.json())
        if response.status_code == 202 and wait and result.job_id:
            job = self.wait_job(result.job_id)
            return self.verification(job.verification_id or result.id)
        return result

    def verifications(self) -> list[VerificationResult]:
        """Every verification of the tenant, oldest first (all pages)."""
        return [_verification(v) for v in self.pages("/v1/verifications")]

    def verification(self, verification_id: str) -> VerificationResult:
        return _verification(self._json("GET", f"/v1/verifications/{verification_id}"))

    def verification_html(self, verification_id: str) -> str:
        path = f"/v1/verifications/{verification_id}/report.html"
        return self.request("GET", path, headers={"Accept": "text/html"}).text

    def job(self, job_id: str) -> Job:
        return _job(self._json("GET", f"/v1/jobs/{job_id}"))

    def cancel_job(self, job_id: str) -> Job:
        return _job(self._json("POST", f"/v1/jobs/{job_id}/cancel"))

    def delete_verification(self, verification_id: str) -> None:
        """Delete a verification and its job (cancelled first when unfinished)."""
        self.request("DELETE", f"/v1/verifications/{verification_id}")

    def poll_job(self, job_id: str) -> Iterator[Job]:
        """The job's states until it is done (the last one yielded is terminal)."""
        delay = POLL_START_S
        while True:
            job = self.job(job_id)
            yield job
            if job.done:
                return
            self._sleep(delay)
            delay = min(2 * delay, POLL_MAX_S)

    def wait_job(self, job_id: str) -> Job:
        """Follow a job to its end; a progress bar on a terminal; Ctrl-C cancels it.

        Returns the succeeded job; raises `JobFailed` or `Cancelled` otherwise."""
        show = self.progress if self.progress is not None else sys.stderr.isatty()
        bar = _ProgressBar(job_id) if show else None
        try:
            for job in self.poll_job(job_id):
                if bar is not None:
                    bar.update(job)
        except KeyboardInterrupt:
            try:
                self.cancel_job(job_id)
            finally:
                if bar is not None:
                    bar.close()
            raise
        if bar is not None:
            bar.close()
        if job.status == "failed":
            raise JobFailed(int((job.error or {}).get("status", 500)), job.error or {})
        if job.status == "cancelled":
            raise Cancelled(f"job {job_id} was cancelled")
        return job

    # -- design studies (docs/studies.md)
    def create_study(self, document: Mapping[str, Any]) -> StudyInfo:
        """``POST /v1/studies``: the study, queued (follow it with `wait_study`)."""
        return _study(self._json("POST", "/v1/studies", json=dict(document)))

    def studies(self) -> list[StudyInfo]:
        """Every study of the tenant, oldest first (all pages)."""
        return [_study(s) for s in self.pages("/v1/studies")]

    def study(self, study_id: str) -> StudyInfo:
        return _study(self._json("GET", f"/v1/studies/{study_id}"))

    def cancel_study(self, study_id: str) -> StudyInfo:
        return _study(self._json("POST", f"/v1/studies/{study_id}/cancel"))

    def delete_study(self, study_id: str) -> None:
        """Delete a study and its rows (cancelled first when unfinished)."""
        self.request("DELETE", f"/v1/studies/{study_id}")

    def wait_study(self, study_id: str) -> StudyInfo:
        """Poll a study until it has finished (succeeded, failed or cancelled)."""
        delay = POLL_START_S
        while not (info := self.study(study_id)).done:
            self._sleep(delay)
            delay = min(2 * delay, POLL_MAX_S)
        return info

    def study_rows(self, study_id: str, page: int = 1000) -> list[dict[str, Any]]:
        """Every stored row of a study, by index (read page by page)."""
        rows: list[dict[str, Any]] = []
        while True:
            params = {"offset": len(rows), "limit": page}
            items = self._json("GET", f"/v1/studies/{study_id}/results", params=params)["items"]
            rows += items
            if len(items) < page:
                return rows

    def study_table(self, study_id: str, format: str = "parquet") -> bytes:
        """The study's table as ``csv`` or ``parquet`` bytes."""
        path = f"/v1/studies/{study_id}/results"
        return self.request("GET", path, params={"format": format}).content


class _ProgressBar:
    """rich's progress bar on stderr: pairs done of pairs total, nodes and bounds."""

    def __init__(self, job_id: str) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self._progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.0f}/{task.total:.0f} pairs"),
            TextColumn("{task.fields[detail]}"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self._task = self._progress.add_task(f"job {job_id}", total=None, detail="queued")
        self._progress.start()

    def update(self, job: Job) -> None:
        p = job.progress
        detail = f"{job.status}, {p.nodes} nodes"
        if p.lower_m is not None and p.upper_m is not None:
            detail += f", [{p.lower_m * 1e3:.1f}, {p.upper_m * 1e3:.1f}] mm"
        total = p.pairs_total or None
        self._progress.update(self._task, completed=p.pairs_done, total=total, detail=detail)

    def close(self) -> None:
        self._progress.stop()


def _seconds(value: str) -> float:
    """A Retry-After value: delta-seconds (an HTTP date counts as 1 s)."""
    try:
        return max(0.0, float(value))
    except ValueError:
        return 1.0


def _bytes(value: str | bytes) -> bytes:
    return value.encode("utf-8") if isinstance(value, str) else value


def _present(body: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in body.items() if v is not None}


def _error(response: httpx.Response) -> CablespanError:
    try:
        problem = response.json()
    except ValueError:
        problem = {"title": response.reason_phrase, "detail": response.text[:500]}
    if not isinstance(problem, dict):
        problem = {"detail": str(problem)}
    if response.status_code == 422:
        errors = problem.get("errors") or []
        detail = str(problem.get("detail", ""))
        field_name, sep, message = detail.partition(": ")
        if not sep:  # a detail that names no field (a budget ran out)
            field_name, message = "", detail
        if errors and isinstance(errors[0], dict) and "loc" in errors[0]:
            field_name = loc_field(errors[0]["loc"]) or field_name
            message = str(errors[0].get("msg", message))
        return RemoteInputError(field_name, message or detail, problem)
    return ApiError(response.status_code, problem)
