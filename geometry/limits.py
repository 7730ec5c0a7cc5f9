"""Every limit and default of cablespan, in one table (`LIMITS`).

Each entry is one value a user can meet: a cap of the server (``setting``: read
from the environment variable ``CABLESPAN_<NAME>`` by `cablespan.service.settings`),
or an option of a computation with its default and its valid range (a request's
field, a command-line option and a field of the option dataclasses of
`cablespan.geometry.options`). Everything else is derived from this table: the
server's `Settings` fields, the option dataclasses' defaults and their validation,
the command line's defaults and ``--help`` texts, the OpenAPI bounds of the request
models and the table of ``docs/limits.md`` (`markdown_table`, written by
``python -m cablespan.geometry.limits docs/limits.md``).

An option's valid range has two parts: its own (``minimum``, ``exclusive_minimum``,
``maximum``: what the computation accepts, also in the library) and the server's
(``at_least``, ``at_most``: the name of the setting holding it, applied by both
edges, the command line and HTTP, with the value of the same `Settings`).

This module is the core's: plain numbers and one check (`Limit.check`), no import
of the service.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

from cablespan.geometry.errors import InputError

MIB = 1024 * 1024

# Sections of the table, in the order of docs/limits.md.
GROUPS = {
    "request": "Request size",
    "document": "Documents",
    "cost": "Computation cost",
    "service": "Service",
    "option": "Options of a computation",
}
# Unit words of the messages ("expected a positive number of metres").
_UNIT_WORDS = {"m": "metres", "s": "seconds", "°": "degrees"}


@dataclass(frozen=True)
class Limit:
    """One limit or default.

    name : the setting's field (``max_samples``) or the option's key in the table
    default : int | float | None (None: no limit unless one is given); a str or a
        bool for a setting that is not a number
    unit : "m", "s", "°", "bytes", "nodes" ... or "" (a count or a ratio)
    doc : one line: what it limits or sets
    group : a key of `GROUPS`
    setting : a server setting, environment variable ``CABLESPAN_<NAME>``
    integer : an integer (booleans refused)
    minimum, exclusive_minimum, maximum : the entry's own valid range
    at_least, at_most : the setting that bounds the option at the edge
    field : the option's name in a request body and the option dataclasses
        (default: `name`)
    option : the command-line option (``--max-nodes``), if any
    kind : "number" (the default), "flag" (true or false), "path", "text" (a string),
        "url" (a database URL, empty for none) or "choice" (one of `choices`): the
        service's settings that are not numbers
    default_text : how the docs say a default of None (``the number of cores``)
    """

    name: str
    default: int | float | str | bool | None
    unit: str
    doc: str
    group: str
    setting: bool = False
    integer: bool = False
    minimum: float | None = None
    exclusive_minimum: float | None = None
    maximum: float | None = None
    at_least: str | None = None
    at_most: str | None = None
    field: str | None = None
    option: str | None = None
    kind: str = "number"
    choices: tuple[str, ...] = ()
    default_text: str | None = None

    @property
    def key(self) -> str:
        """The name of the value in a request and in the option dataclasses."""
        return self.field or self.name

    @property
    def env(self) -> str | None:
        """The environment variable of a setting (None for an option)."""
        return f"CABLESPAN_{self.name.upper()}" if self.setting else None

    @property
    def python_type(self) -> type:
        return int if self.integer else float

    def bounds(
        self, at_least: float | None = None, at_most: float | None = None
    ) -> dict[str, float]:
        """The valid range as pydantic / JSON Schema keywords (ge, gt, le): the entry's
        own, narrowed by the server's `at_least` and `at_most` (the values of the
        settings named by ``self.at_least`` and ``self.at_most``) when given."""
        out: dict[str, float] = {}
        low = self.minimum
        if at_least is not None:
            low = at_least if low is None else max(low, at_least)
        if low is not None:
            out["ge"] = low
        if self.exclusive_minimum is not None and (low is None or low <= self.exclusive_minimum):
            out["gt"] = self.exclusive_minimum
        high = self.maximum
        if at_most is not None:
            high = at_most if high is None else min(high, at_most)
        if high is not None:
            out["le"] = high
        return out

    def check(
        self,
        value: Any,
        field: str | None = None,
        at_least: float | None = None,
        at_most: float | None = None,
        nullable: bool = False,
    ) -> Any:
        """`value` if it is in range, else an InputError naming `field` (default `key`).

        at_least, at_most : the server's bounds (the values of the settings named
            by ``self.at_least`` and ``self.at_most``), or None (the library)
        nullable : None is accepted (and returned)
        An integral float (``3.0``, which JSON Schema counts as an integer) is an
        integer; a too large integer is refused, never converted to inf.
        """
        field = self.key if field is None else field
        if value is None and nullable:
            return None
        if self.integer:
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int):
                raise InputError(field, f"= {value!r}; expected {self._expected()}")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(field, f"expected a number, got {value!r}")
            if not _finite(value):
                raise InputError(field, f"= {value!r}; expected {self._expected()}")
            value = float(value)
        low_ok = (self.minimum is None or value >= self.minimum) and (
            self.exclusive_minimum is None or value > self.exclusive_minimum
        )
        if not low_ok:
            raise InputError(field, f"= {value!r}; expected {self._expected()}")
        if self.maximum is not None and value > self.maximum:
            raise InputError(field, f"= {value!r}; expected {self._expected()}")
        unit = f" {self.unit}" if self.unit in ("m", "s", "°") else ""
        if at_least is not None and value < at_least:
            raise InputError(
                field, f"= {value:g} is below this server's minimum {at_least:g}{unit}"
            )
        if at_most is not None and value > at_most:
            raise InputError(field, f"= {value:g}; at most {at_most:g}{unit} allowed")
        return value

    def _expected(self) -> str:
        """What a valid value is, as the messages say it."""
        if self.integer:
            text = f"an integer >= {self.minimum:g}" if self.minimum is not None else "an integer"
            if self.maximum is not None:
                text = f"an integer from {self.minimum:g} to {self.maximum:g}"
            return text
        words = _UNIT_WORDS.get(self.unit)
        if self.exclusive_minimum == 0:
            text = f"a positive number of {words}" if words else "a positive number"
        elif self.minimum is not None:
            text = f"a number >= {self.minimum:g}" + (f" ({words})" if words else "")
        else:
            text = "a finite number"
        if self.maximum is not None:
            text += f", at most {self.maximum:g}"
        return text

    def range_text(self) -> str:
        """The valid range, for the docs and ``--help``: ``>= 1``, ``> 0 m`` ..."""
        if self.kind == "choice":
            return "one of " + ", ".join(f"`{c}`" for c in self.choices)
        if self.kind == "flag":
            return "`true` or `false`"
        if self.kind == "path":
            return "a directory"
        if self.kind == "text":
            return "a string"
        if self.kind == "url":
            return "empty or `postgresql://user:password@host:port/dbname`"
        parts = []
        if self.minimum is not None:
            parts.append(f">= {_number(self.minimum)}")
        if self.exclusive_minimum is not None:
            parts.append(f"> {_number(self.exclusive_minimum)}")
        if self.maximum is not None:
            parts.append(f"<= {_number(self.maximum)}")
        if self.at_least is not None:
            parts.append(f">= `{self.at_least}`")
        if self.at_most is not None:
            parts.append(f"<= `{self.at_most}`")
        return ", ".join(parts)


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the float range
        return False


def _number(value: float | int | None) -> str:
    """A value as the docs print it: 1,000,000; 1e-09; 52428800 bytes as 50 MiB."""
    if value is None:
        return "none"
    if isinstance(value, int) and not isinstance(value, bool):
        if value >= MIB and value % MIB == 0:
            return f"{value // MIB} MiB"
        return f"{value:,}"
    return f"{value:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def _default_text(entry: Limit) -> str:
    """A default as the docs print it, with its unit (none for a count or bytes in MiB)."""
    value, unit = entry.default, entry.unit
    if value in (None, "") and entry.default_text is not None:
        return entry.default_text
    if entry.kind == "url" and not value:
        return "empty"
    if entry.kind != "number":
        return f"`{str(value).lower() if isinstance(value, bool) else value}`"
    text = _number(value)
    if value is None or not unit or text.endswith("MiB"):
        return text
    return f"{text}°" if unit == "°" else f"{text} {unit}"


def _setting(name, default, unit, doc, group, **kw) -> Limit:
    return Limit(name, default, unit, doc, group, setting=True, **kw)


def _option(name, default, unit, doc, **kw) -> Limit:
    return Limit(name, default, unit, doc, "option", **kw)


LIMITS: tuple[Limit, ...] = (
    # ------------------------------------------------------------------ request size
    _setting(
        "max_body_bytes",
        50 * MIB,
        "bytes",
        "Whole request body, JSON or multipart, counted on the stream.",
        "request",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_uploads",
        256,
        "",
        "Files (and fields) of one multipart body.",
        "request",
        integer=True,
        minimum=1,
    ),
    # ------------------------------------------------------------------ documents
    _setting(
        "max_triangles",
        200_000,
        "",
        "Triangles per mesh.",
        "document",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_vertices", 1_000_000, "", "Vertices per mesh.", "document", integer=True, minimum=1
    ),
    _setting("max_links", 64, "", "Links per device.", "document", integer=True, minimum=1),
    _setting("max_joints", 64, "", "Joints per device.", "document", integer=True, minimum=1),
    _setting(
        "max_devices", 16, "", "Devices per verification.", "document", integer=True, minimum=1
    ),
    _setting(
        "max_keyframes",
        10_000,
        "",
        "Keyframes of one keyframed sweep.",
        "document",
        integer=True,
        minimum=2,
    ),
    _setting("max_cables", 64, "", "Cables per robot.", "document", integer=True, minimum=1),
    # Fixed caps of the published document formats (their JSON Schema states them, so
    # they are not settings): every string and every list of a document has a cap.
    Limit(
        "max_name_chars",
        256,
        "characters",
        "A name or an id (robot, cable, device, link, joint, obstacle, study, a file "
        "field); no control characters (U+0000-U+001F, U+007F-U+009F) nor bidirectional "
        "controls (U+202A-U+202E, U+2066-U+2069).",
        "document",
        integer=True,
        minimum=1,
    ),
    Limit(
        "max_text_chars",
        4096,
        "characters",
        "Free text (description, note, source); no NUL nor bidirectional controls.",
        "document",
        integer=True,
        minimum=1,
    ),
    Limit(
        "max_list_items",
        1024,
        "",
        "Any list of a document without a cap of its own (a link's shapes, obstacles, "
        "admissible links, paving pairs, joint ranges and values, study parameters).",
        "document",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_magnitude",
        1e9,
        "",
        "Largest absolute value of any number in a robot, workspace or device document, in "
        "its own unit (metres or millimetres, degrees, indices), and of decoded mesh "
        "coordinates: every derived length, area and volume stays finite.",
        "document",
        exclusive_minimum=0,
    ),
    # ------------------------------------------------------------------ computation cost
    _setting(
        "max_samples",
        15,
        "",
        "Sampled spans: grid values per axis (15⁶ = 11.4 M poses).",
        "cost",
        integer=True,
        minimum=1,
        maximum=40,
    ),
    _setting(
        "min_tolerance_m",
        1e-9,
        "m",
        "Smallest tolerance_m accepted (1 nm; far below CAD precision).",
        "cost",
        exclusive_minimum=0,
    ),
    _setting(
        "enclosure_max_nodes",
        1_000_000,
        "nodes",
        "Certified enclosure budget, all cables together.",
        "cost",
        integer=True,
        minimum=1,
    ),
    _setting(
        "min_resolution_deg",
        0.1,
        "°",
        "Smallest resolution_deg and paving_resolution_deg (admissible ranges of revolute "
        "joints, the paving's angles).",
        "cost",
        exclusive_minimum=0,
    ),
    _setting(
        "min_resolution_m",
        1e-4,
        "m",
        "Smallest resolution_m and paving_resolution_m (admissible ranges of prismatic "
        "joints, the paving's positions).",
        "cost",
        exclusive_minimum=0,
    ),
    _setting(
        "max_paving_boxes",
        512,
        "",
        "Sub-boxes (exact decisions) of one pair's workspace paving.",
        "cost",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_nodes",
        200_000,
        "nodes",
        "max_nodes and exact_max_nodes: nodes per (cable, link) pair.",
        "cost",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_time_limit_s",
        900.0,
        "s",
        "Largest time_limit_s: the whole request, spans included.",
        "cost",
        exclusive_minimum=0,
    ),
    _setting(
        "spans_time_limit_s",
        60.0,
        "s",
        "Time budget of one POST /v1/spans computation.",
        "cost",
        exclusive_minimum=0,
    ),
    # ------------------------------------------------------------------ service
    _setting(
        "data_dir",
        "cablespan-data",
        "",
        "Data directory (SQLite, blobs).",
        "service",
        kind="path",
    ),
    _setting(
        "database_url",
        "",
        "",
        "The store: empty for the SQLite file of data_dir (one server), or a PostgreSQL "
        "database shared by several replicas.",
        "service",
        kind="url",
    ),
    _setting(
        "auth",
        "on",
        "",
        "'off' only for local use without API keys.",
        "service",
        kind="choice",
        choices=("on", "off"),
    ),
    _setting(
        "workers",
        None,
        "",
        "Worker processes.",
        "service",
        integer=True,
        minimum=1,
        default_text="the number of cores",
    ),
    _setting(
        "queue_size",
        64,
        "",
        "Queued jobs before 503 + Retry-After.",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "prepared_cache_size",
        32,
        "",
        "Prepared inputs and span sets each worker keeps (LRU).",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "warm_workers",
        True,
        "",
        "Each worker loads every compiled kernel before taking work.",
        "service",
        kind="flag",
    ),
    _setting(
        "inline_wait_s",
        2.0,
        "s",
        "How long POST /v1/verifications waits before answering 202.",
        "service",
        minimum=0,
    ),
    _setting(
        "per_tenant_concurrency",
        4,
        "",
        "Running jobs per tenant before 429 + Retry-After.",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "auth_failure_limit",
        20,
        "",
        "Failed authentications from one client address within auth_failure_window_s "
        "before its requests are refused with 429 + Retry-After (counted per process).",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "auth_failure_prefix_limit",
        100,
        "",
        "Wrong secrets sent for one key prefix (from any address) within "
        "auth_failure_window_s before that key is refused with 429 + Retry-After.",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "auth_failure_window_s",
        60.0,
        "s",
        "The window of the failed-authentication counts: a failure older than this no "
        "longer counts.",
        "service",
        minimum=1,
        maximum=86_400,
    ),
    _setting(
        "key_last_use_interval_s",
        60.0,
        "s",
        "How often a key's last use is written to the store (at most once per key, per "
        "process, per this many seconds): the precision of `keys list`'s last use.",
        "service",
        minimum=0,
    ),
    _setting(
        "tenant_requests_per_s",
        100.0,
        "",
        "Requests per second a tenant may send to /v1 (per replica), on average; more "
        "are answered 429 with Retry-After.",
        "service",
        exclusive_minimum=0,
    ),
    _setting(
        "tenant_request_burst",
        500,
        "",
        "Requests a tenant may send at once above its rate (the token bucket's size).",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_stored_per_tenant",
        10_000,
        "",
        "Robots, devices, verifications and studies a tenant may store, each; one more "
        "is answered 403 quota-exceeded (delete some first).",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_stored_bytes_per_tenant",
        1024 * MIB,
        "bytes",
        "Bytes a tenant may store in all (robots, devices with their meshes, "
        "verifications with their reports, span sets, studies with their points); a "
        "write that would pass it is answered 403 quota-exceeded.",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "db_busy_timeout_s",
        10.0,
        "s",
        "How long a database write waits for another writer's lock.",
        "service",
        exclusive_minimum=0,
    ),
    _setting(
        "job_progress_interval_s",
        0.25,
        "s",
        "Least time between two progress writes of one job.",
        "service",
        exclusive_minimum=0,
    ),
    _setting(
        "job_lease_s",
        30.0,
        "s",
        "A job's lease: a replica renews the leases of its jobs every third of it; a job "
        "whose lease ran out (its replica died) is claimed and rerun by another.",
        "service",
        minimum=0.3,
    ),
    _setting(
        "job_max_attempts",
        3,
        "",
        "Claims of one job before it is failed (each replica running it died).",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "drain_timeout_s",
        20.0,
        "s",
        "On SIGTERM: how long running jobs may finish before they are handed back to "
        "the other replicas.",
        "service",
        minimum=0,
    ),
    _setting(
        "idempotency_pending_s",
        300.0,
        "s",
        "How long an Idempotency-Key stays reserved by a request that never answered "
        "(its replica died) before a retry may run it again.",
        "service",
        exclusive_minimum=0,
    ),
    _setting(
        "log_level",
        "info",
        "",
        "Log level of the service.",
        "service",
        kind="choice",
        choices=("debug", "info", "warning", "error"),
    ),
    # ------------------------------------------------------------------ design studies
    _setting(
        "dask_scheduler",
        "",
        "",
        "Design studies and exact mode's fan-out (`exact_fanout`): the address of an "
        "existing Dask scheduler (tcp://host:8786) or its scheduler file; empty: a local "
        "cluster of `workers` worker processes, started with the study, and no fan-out.",
        "service",
        kind="text",
        default_text="empty (a local cluster)",
    ),
    _setting(
        "exact_fanout",
        True,
        "",
        "With `dask_scheduler` given: the pairs of each exact-mode verification "
        "(POST /v1/verify, jobs) run on that cluster's workers, through one client per "
        "service worker (same results); a scheduler unreachable, or lost mid-call, is a "
        "503. Off, or without a scheduler: in the service's worker process.",
        "service",
        kind="flag",
    ),
    Limit(
        "page_items",
        100,
        "",
        "Items of a page of a list (GET /v1/robots ...) when the request gives no limit.",
        "service",
        integer=True,
        minimum=1,
    ),
    Limit(
        "max_page_items",
        1000,
        "",
        "Largest limit of a page of a list.",
        "service",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_study_points",
        100_000,
        "",
        "Points (verifications) of one design study, sampled or optimised.",
        "cost",
        integer=True,
        minimum=1,
    ),
    _setting(
        "max_concurrent_studies",
        2,
        "",
        "Unfinished design studies per tenant before 429 + Retry-After.",
        "service",
        integer=True,
        minimum=1,
    ),
    # ------------------------------------------------------------------ options
    _option(
        "samples",
        9,
        "",
        "Sampled spans: grid values per workspace axis (not certified).",
        integer=True,
        minimum=1,
        maximum=40,
        at_most="max_samples",
        option="--samples",
    ),
    _option(
        "span_tolerance_m",
        1e-6,
        "m",
        "Certified spans: branch-and-bound stopping gap.",
        exclusive_minimum=0,
        at_least="min_tolerance_m",
        field="tolerance_m",
        option="--tolerance",
    ),
    _option(
        "tolerance_m",
        1e-3,
        "m",
        "Verification: target width of each [lower, upper].",
        exclusive_minimum=0,
        at_least="min_tolerance_m",
        option="--tolerance",
    ),
    _option(
        "safety_margin_m",
        0.0,
        "m",
        "Added to each cable's radius to form the margin.",
        minimum=0,
        option="--margin",
    ),
    _option(
        "span_max_nodes",
        20_000,
        "nodes",
        "Span mode: sub-boxes per (cable, link) pair before 'undecided'.",
        integer=True,
        minimum=1,
        at_most="max_nodes",
        field="max_nodes",
        option="--max-nodes",
    ),
    _option(
        "exact_max_nodes",
        50_000,
        "nodes",
        "Exact mode: nodes per (cable, link) pair before 'undecided' (the budget that "
        "stops a pair: a count of work, the same on any machine).",
        integer=True,
        minimum=1,
        at_most="max_nodes",
        option="--exact-max-nodes",
    ),
    _option(
        "time_limit_s",
        300.0,
        "s",
        "Wall-clock safety cap of a verification, spans included: the budgets that decide "
        "a result count nodes; a pair it cuts says stop_reason 'time'.",
        exclusive_minimum=0,
        at_most="max_time_limit_s",
        option="--time-limit",
    ),
    _option(
        "exact_workers",
        1,
        "",
        "Exact mode: pairs searched at once in forked processes (local runs; the verdicts "
        "do not depend on it).",
        integer=True,
        minimum=1,
        maximum=256,
        option="--exact-workers",
    ),
    _option(
        "progress_every",
        500,
        "nodes",
        "Exact mode: nodes between two progress reports.",
        integer=True,
        minimum=1,
    ),
    _option(
        "pair_time_limit_s",
        None,
        "s",
        "Exact mode: wall-clock safety cap of one pair (none: only time_limit_s); a pair it "
        "cuts stops with stop_reason 'time'.",
        exclusive_minimum=0,
    ),
    _option(
        "max_total_nodes",
        None,
        "nodes",
        "Exact mode: nodes of all pairs together (none: no cap), shared in passes of equal "
        "shares, decisions first: the same on any machine and worker count.",
        integer=True,
        minimum=1,
    ),
    _option(
        "resolution_deg",
        1.0,
        "°",
        "Admissible ranges: smallest cell of a revolute joint.",
        exclusive_minimum=0,
        at_least="min_resolution_deg",
        option="--resolution-deg",
    ),
    _option(
        "resolution_m",
        1e-3,
        "m",
        "Admissible ranges: smallest cell of a prismatic joint.",
        exclusive_minimum=0,
        at_least="min_resolution_m",
        option="--resolution-m",
    ),
    _option(
        "paving_resolution_m",
        0.25,
        "m",
        "Paving: widest undecided or collision sub-box along a position axis.",
        exclusive_minimum=0,
        at_least="min_resolution_m",
        option="--paving-resolution-m",
    ),
    _option(
        "paving_resolution_deg",
        10.0,
        "°",
        "Paving: widest undecided or collision sub-box along an Euler angle.",
        exclusive_minimum=0,
        at_least="min_resolution_deg",
        option="--paving-resolution-deg",
    ),
    _option(
        "request_max_triangles",
        None,
        "",
        "Triangle cap per mesh of one verification.",
        integer=True,
        minimum=1,
        at_most="max_triangles",
        field="max_triangles",
        option="--max-triangles",
        default_text="the setting `max_triangles`",
    ),
    _option(
        "admissible_cell_nodes",
        300,
        "nodes",
        "Admissible ranges: exact-mode nodes per decision of one cell (a cell left "
        "undecided is split).",
        integer=True,
        minimum=1,
    ),
    _option(
        "admissible_max_cells",
        4096,
        "",
        "Admissible ranges: exact decisions per (link, joint) (a count of work, so the "
        "ranges are the same on any machine); once spent, no cell is split.",
        integer=True,
        minimum=1,
    ),
    _option(
        "paving_box_nodes",
        2000,
        "nodes",
        "Paving: exact-mode nodes per decision of one sub-box (a box left undecided is split).",
        integer=True,
        minimum=1,
    ),
    _option(
        "enclosure_nodes",
        5_000_000,
        "nodes",
        "Library's certified enclosure (Tolerances.enclosure_max_nodes): node budget, all "
        "cables together; the server and the command line use the setting "
        "enclosure_max_nodes.",
        integer=True,
        minimum=1,
        field="enclosure_max_nodes",
    ),
    _option(
        "tessellation_m",
        1e-4,
        "m",
        "Cylinders and spheres become circumscribed polyhedra sticking out of the true "
        "shape by at most this.",
        exclusive_minimum=0,
    ),
    _option(
        "swept_step_deg",
        15.0,
        "°",
        "Swept volumes (display only): largest step of a revolute coordinate between two "
        "sampled poses.",
        exclusive_minimum=0,
    ),
    _option(
        "swept_step_m",
        0.01,
        "m",
        "Swept volumes: largest step of a prismatic coordinate.",
        exclusive_minimum=0,
    ),
    _option(
        "swept_step_s",
        0.1,
        "",
        "Swept volumes: largest step of a keyframe parameter s.",
        exclusive_minimum=0,
    ),
    _option(
        "swept_max_cells",
        32,
        "",
        "Swept volumes: hull cells per link.",
        integer=True,
        minimum=1,
    ),
    _option(
        "exit_length_m",
        0.05,
        "m",
        "Interference: length of cable next to an anchor that is not checked (cables "
        "sharing an anchor; every cable at its base anchor against the environment).",
        minimum=0,
        option="--exit-length",
    ),
    _option(
        "interference_max_nodes",
        200_000,
        "nodes",
        "Interference checks: pose boxes per pair before 'undecided'.",
        integer=True,
        minimum=1,
        at_most="max_nodes",
        option="--interference-max-nodes",
    ),
    _option(
        "trajectory_max_nodes",
        100_000,
        "nodes",
        "Trajectory checks: time intervals per pair before 'undecided'.",
        integer=True,
        minimum=1,
        at_most="max_nodes",
        option="--trajectory-max-nodes",
    ),
    _option(
        "swept_simplify_m",
        1e-3,
        "m",
        "Swept volumes: a link's hull is simplified to within this first.",
        exclusive_minimum=0,
    ),
    _option(
        "swept_hull_vertices",
        32,
        "vertices",
        "Swept volumes: the link's hull is simplified (doubling swept_simplify_m) until it "
        "has at most this many vertices.",
        integer=True,
        minimum=4,
    ),
    _option(
        "swept_max_poses",
        512,
        "poses",
        "Swept volumes: hull input poses per link (cells × 2^coordinates corners); a "
        "finer grid is coarsened to fit it and max_cells.",
        integer=True,
        minimum=1,
    ),
    _option(
        "swept_coarsest_step_deg",
        90.0,
        "°",
        "Swept volumes: coarsest revolute step a grid is coarsened to; a link needing a "
        "coarser one to fit the budgets is not drawn (the report says so).",
        exclusive_minimum=0,
    ),
    _option(
        "report_link_triangles",
        2000,
        "triangles",
        "Report (display only): a link mesh drawn in the 3D view is decimated to at most "
        "this many triangles; verification always uses the full mesh.",
        integer=True,
        minimum=12,
    ),
    _option(
        "report_witness_meshes",
        8,
        "",
        "Report: witness links drawn as meshes, the most severe pairs first (every pair "
        "stays in the table and the scene data).",
        integer=True,
        minimum=0,
    ),
    _option(
        "report_frame_margin",
        0.25,
        "",
        "Report: the 3D view is framed on the device's bounding box grown by this share "
        "of its largest side (plus report_frame_pad_m); spans are clipped to that box.",
        minimum=0,
    ),
    _option(
        "report_frame_pad_m",
        0.05,
        "m",
        "Report: metres added on every side of the 3D view's box.",
        minimum=0,
    ),
    _option(
        "swept_max_triangles",
        20000,
        "triangles",
        "Swept volumes: triangles of one displayed swept volume; a larger union is "
        "simplified (coarser tolerance) until it fits.",
        integer=True,
        minimum=12,
    ),
)

BY_NAME: dict[str, Limit] = {entry.name: entry for entry in LIMITS}
SETTINGS: tuple[Limit, ...] = tuple(entry for entry in LIMITS if entry.setting)
OPTIONS: tuple[Limit, ...] = tuple(entry for entry in LIMITS if not entry.setting)


def limit(name: str) -> Limit:
    """The entry named `name` (a KeyError names an unknown one)."""
    return BY_NAME[name]


def default(name: str) -> Any:
    """The default of the entry named `name`."""
    return BY_NAME[name].default


def markdown_table(table: tuple[Limit, ...] = LIMITS) -> str:
    """The table of docs/limits.md: every entry, by group, with its default, range,
    unit and environment variable."""
    lines: list[str] = []
    for group, title in GROUPS.items():
        entries = [e for e in table if e.group == group]
        if not entries:
            continue
        if lines:
            lines.append("")
        lines += [f"### {title}", ""]
        if group == "option":
            lines += [
                "| option | field | command line | default | valid range | meaning |",
                "|---|---|---|---|---|---|",
            ]
            for e in entries:
                option = f"`{e.option}`" if e.option else "none"
                lines.append(
                    f"| `{e.name}` | `{e.key}` | {option} | {_default_text(e)} | "
                    f"{e.range_text()} | {e.doc} |"
                )
        else:
            lines += [
                "| setting | variable | default | valid range | meaning |",
                "|---|---|---|---|---|",
            ]
            for e in entries:
                env = f"`{e.env}`" if e.setting else "fixed (published in the schema)"
                lines.append(
                    f"| `{e.name}` | {env} | {_default_text(e)} | {e.range_text()} | {e.doc} |"
                )
    return "\n".join(lines)


BEGIN = "<!-- limits table: generated by `python -m cablespan.geometry.limits docs/limits.md` -->"
END = "<!-- end of limits table -->"


def with_table(text: str, table: tuple[Limit, ...] = LIMITS) -> str:
    """`text` (docs/limits.md) with the block between `BEGIN` and `END` replaced by
    `markdown_table`; a ValueError when either marker is missing."""
    start = text.index(BEGIN) + len(BEGIN)
    end = text.index(END)
    return text[:start] + "\n\n" + markdown_table(table) + "\n\n" + text[end:]


def main(argv: list[str]) -> int:
    """``python -m cablespan.geometry.limits [FILE]``: print the table, or rewrite
    FILE's generated block."""
    if not argv:
        print(markdown_table())
        return 0
    from pathlib import Path

    path = Path(argv[0])
    path.write_text(with_table(path.read_text(encoding="utf-8")), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
