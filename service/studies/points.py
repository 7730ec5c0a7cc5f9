"""One point of a study: the base design with the point's values, certified.

`run_point` is the task a Dask worker runs (a plain function of picklable values):
it writes the point into the base (`cablespan.geometry.design.study_space.apply_point`),
builds the verification's input through the request model
(`cablespan.service.verify_input.request_input`, the path of ``POST /v1/verify``) and
runs `cablespan.service.usecases.verification_report`. The span set is computed once
per worker process for each robot and workspace (`span_cache`, keyed by
`cablespan.service.designs.span_set_id`) and reused by every point that shares them.

The row it returns holds only what the verification decides (no timing), so the
same point gives the same row, bit for bit, in any process: `ROW_COLUMNS` lists its
keys. A point that is not a valid design is a row with ``status = "failed"`` and
the error's field and message; the study goes on.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from cablespan.geometry.design.study_space import Parameter, apply_point
from cablespan.geometry.errors import BudgetExceeded, InputError
from cablespan.geometry.exact.results import VERDICTS as EXACT_VERDICTS
from cablespan.geometry.model.device import Device
from cablespan.geometry.model.sweep import sweep_from_dict
from cablespan.geometry.span_mode.results import VERDICTS as SPAN_VERDICTS
from cablespan.service.designs import span_set_id
from cablespan.service.documents import DeviceSweep, device_limits, parse_device
from cablespan.service.executor import PreparedCache
from cablespan.service.requests import check_body, request_models
from cablespan.service.store import content_id
from cablespan.service.usecases import spans, verification_report
from cablespan.service.verify_input import MeshSources, verify_input

from cablespan.documents_io import check_magnitudes

if TYPE_CHECKING:
    from cablespan.service.settings import Settings

# Every verdict of either mode, each a count column of the table.
VERDICTS: tuple[str, ...] = tuple(dict.fromkeys((*SPAN_VERDICTS, *EXACT_VERDICTS)))
# The columns of a row after the parameters' values, in order (docs/studies.md §3).
ROW_COLUMNS: tuple[str, ...] = (
    "index",
    "status",
    *(f"n_{v}" for v in VERDICTS),
    "feasible",
    "min_clearance_lower_m",
    "min_clearance_upper_m",
    "worst_device",
    "worst_cable",
    "worst_link",
    "worst_lower_m",
    "worst_upper_m",
    "work",
    "spans_id",
    "error_field",
    "error_message",
)
# What this worker process keeps between points, by content: the span sets (robot,
# workspace, method), the parsed devices (their documents) and the request models
# (the settings).
span_cache = PreparedCache(8)
device_cache = PreparedCache(32)
links_cache = PreparedCache(8)
model_cache = PreparedCache(4)


# The content hash of each device's ``links`` list, by identity: a point's body
# shares its base's lists where no parameter changes them
# (`cablespan.geometry.design.study_space.apply_point`), so the meshes are hashed once
# per worker, not once per point. Each entry keeps its list alive (no id is reused).
_links_hashes: dict[int, tuple[Any, str]] = {}
_LINKS_HASHES = 64


def links_hash(links: Any) -> str:
    """The content id of a device document's ``links`` (hashed once per list object)."""
    hit = _links_hashes.get(id(links))
    if hit is not None and hit[0] is links:
        return hit[1]
    digest = content_id("links", links)
    if len(_links_hashes) >= _LINKS_HASHES:
        _links_hashes.clear()
    _links_hashes[id(links)] = (links, digest)
    return digest


def _device_key(data: Any, field: str, limits: Any) -> str:
    """A device document's cache key: its content, the links by `links_hash`."""
    if isinstance(data, dict) and isinstance(data.get("links"), list):
        data = {**data, "links": links_hash(data["links"])}
    return content_id("dev", {"field": field, "limits": repr(limits), "doc": data})


def inline_only(spec: dict, field: str) -> bytes:
    """The mesh resolver of a study: its meshes are inline, never files or uploads."""
    raise InputError(field, "a study's meshes must be inline (data_base64 or vertices)")


def run_point(
    base: dict[str, Any],
    parameters: Sequence[Parameter],
    values: Sequence[float],
    index: int,
    settings: Settings,
) -> dict[str, Any]:
    """The row of point ``index`` (values in the order of ``parameters``)."""
    row: dict[str, Any] = {c: None for c in ROW_COLUMNS}
    row["index"] = int(index)
    for p, v in zip(parameters, values, strict=True):
        row[p.path] = float(v)
    try:
        body = apply_point(base, parameters, values)
        inp = point_input(body, settings)
        key = span_set_id(inp.spans)
        span_set = span_cache.get(key, lambda: spans(inp.spans))
        report = verification_report(inp, span_set=span_set)
    except (InputError, BudgetExceeded) as exc:
        row["status"] = "failed"
        row["error_field"] = getattr(exc, "field", "") or ""
        row["error_message"] = getattr(exc, "message", str(exc))
        return row
    summary = report["summary"]
    counts = summary["verdicts"]
    row["status"] = "ok"
    for v in VERDICTS:
        row[f"n_{v}"] = int(counts.get(v, 0))
    row["feasible"] = all(r["verdict"] == "clear" for r in report["results"])
    row["min_clearance_lower_m"] = float(summary["clearance"]["lower_m"])
    row["min_clearance_upper_m"] = float(summary["clearance"]["upper_m"])
    worst = summary["worst"]
    row["worst_device"] = worst["device"]
    row["worst_cable"] = str(worst["cable"])
    row["worst_link"] = worst["link"]
    row["worst_lower_m"] = float(worst["lower_m"])
    row["worst_upper_m"] = float(worst["upper_m"])
    row["work"] = int(report.get("nodes", report.get("queries", 0)))
    row["spans_id"] = key
    return row


def run_points(
    base: dict[str, Any],
    parameters: Sequence[Parameter],
    items: Sequence[tuple[int, Sequence[float]]],
    settings: Settings,
) -> list[dict[str, Any]]:
    """The rows of several points, ``(index, values)`` each: one task carrying
    several points, so that a large cluster's scheduler hands out fewer tasks."""
    return [run_point(base, parameters, values, index, settings) for index, values in items]


def point_input(body: dict[str, Any], settings: Settings) -> Any:
    """The `VerifyInput` of one point's body, as `cablespan.service.verify_input.request_input`
    builds it, each device parsed once per worker for its document's content."""
    model = model_cache.get(settings, lambda: request_models(settings).verify)
    values = check_body(model, body)
    limits = device_limits(settings, values.get("max_triangles", settings.max_triangles))
    devices = tuple(
        device_cache.get(
            _device_key(data, f"devices[{k}]", limits),
            lambda data=data, k=k: _device(data, f"devices[{k}]", limits, settings),
        )
        for k, data in enumerate(values["devices"])
    )
    return verify_input(values, None, settings, devices=devices, sources=MeshSources(inline_only))


def _device(data: Any, field: str, limits: Any, settings: Settings) -> DeviceSweep:
    """One device of a point. Its links (meshes, hulls) are built once per worker for
    the content of its ``units`` and ``links``: a point that changes only joints (a
    mount, a range) or the sweep reuses them. The joints and the sweep are parsed
    from the point's own document, on a copy without its meshes (the first link a unit
    box, the others frames: the same names and tree, so the same checks), then joined
    to the cached links (`Device` checks the tree again)."""

    def parse(doc: Any) -> DeviceSweep:
        return parse_device(
            doc,
            inline_only,
            limits,
            field,
            settings.max_joints,
            settings.max_keyframes,
            settings.max_magnitude,
        )

    if not isinstance(data, dict) or not isinstance(data.get("links"), list):
        return parse(data)
    links = {"field": field, "limits": repr(limits), "units": data.get("units")}
    links["name"] = data.get("name")
    key = content_id("lnk", {**links, "links": links_hash(data["links"])})

    def parse_links() -> DeviceSweep:
        check_magnitudes(data["links"], f"{field}.links", settings.max_magnitude)
        return parse(data)

    first = links_cache.get(key, parse_links)
    # the first link keeps a unit box (a device needs one), the others become frames
    meshed = [isinstance(ld, dict) and ("mesh" in ld or "meshes" in ld) for ld in data["links"]]
    first_meshed = meshed.index(True) if True in meshed else -1
    skeleton = {
        **data,
        "links": [
            {"name": ld.get("name"), "mesh": {"box": [1.0, 1.0, 1.0]}}
            if k == first_meshed
            else ({"name": ld.get("name")} if meshed[k] else ld)
            for k, ld in enumerate(data["links"])
        ],
    }
    # the links' numbers were checked with them (parse_links); the rest, every point
    check_magnitudes({k: v for k, v in data.items() if k != "links"}, field, settings.max_magnitude)
    joints = parse(skeleton).device.joints
    base = first.device
    device = Device(base.name, base.links, joints, base.units, base.frames, base.notes)
    return DeviceSweep(device, sweep_from_dict(device, data.get("sweep"), f"{field}.sweep"))


def point_columns(parameters: Sequence[Parameter]) -> tuple[str, ...]:
    """Every column of the table: index and status, the parameters, the results."""
    return (ROW_COLUMNS[0], ROW_COLUMNS[1], *(p.path for p in parameters), *ROW_COLUMNS[2:])
