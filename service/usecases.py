"""The two use cases of cablespan, shared by the HTTP routes, the CLI and workers.

`spans` / `spans_report` and `verification_report` take the frozen inputs of
`cablespan.service.documents` and return the core's result or its JSON report. Both run under
one `Budget`: a deadline covering the whole request (the span computation
included) and an optional ``cancel`` flag, checked at every level of the span
enclosure and at every node of the verification. ``progress`` receives dicts
``{"stage", "pairs_done", "pairs_total", "nodes", "lower_m", "upper_m",
"elapsed_s", ...}`` (the job progress of the REST contract); the stages are
``spans``, ``verify`` (span mode's pairs, or exact mode's span pre-pass), ``exact``,
``admissible`` (the (link, joint) items done) and ``paving`` (the boxes decided of
pair ``item``). Progress callbacks count work; they never change a result.

`USECASES` maps a task kind (``"spans"``, ``"verify"``) to its function, for an
executor running tasks in worker processes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from cablespan.geometry.errors import BudgetExceeded, Cancelled, InputError
from cablespan.geometry.limits import default
from cablespan.geometry.options import ExactOptions, VerifyOptions
from cablespan.service.documents import SpansInput, VerifyInput

if TYPE_CHECKING:
    from cablespan.geometry.exact.scheduler import PairEngine
    from cablespan.geometry.exact.search import ExactPairResult, ExactProgress
    from cablespan.geometry.span_mode.search import PairResult
    from cablespan.geometry.spans.span_set import SpanSet

CancelFlag = Callable[[], bool] | Any  # a callable, or anything with is_set() (an Event)
Progress = Callable[[dict[str, Any]], None]
# Smallest time budget handed to a later device once the request's budget is spent:
# it then reports "undecided" pairs instead of failing.
_MIN_TIME_S = 1e-3
# Exact-mode nodes per (cable, link) decision of one admissible-range cell: a cell
# left undecided is split, so a small budget per cell is enough.
ADMISSIBLE_CELL_NODES = default("admissible_cell_nodes")
# Exact-mode nodes per decision of one paving sub-box (a box left undecided is split).
PAVING_BOX_NODES = default("paving_box_nodes")
# The verdicts whose pairs are paved when the request names no pairs: a collision, or
# span mode's possible one.
PAVED_VERDICTS = ("collision", "contact")


def _is_set(cancel: CancelFlag | None) -> bool:
    if cancel is None:
        return False
    is_set = getattr(cancel, "is_set", None)
    return bool(is_set()) if is_set is not None else bool(cancel())


@dataclass
class Budget:
    """The wall-clock deadline and cancel flag of one request.

    time_limit_s : the whole request, from ``started`` (a `time.perf_counter` value)
    cancel : a callable returning True, or an object with ``is_set()``
    """

    time_limit_s: float
    cancel: CancelFlag | None = None
    started: float = field(default_factory=time.perf_counter)

    @property
    def deadline(self) -> float:
        """The `time.perf_counter` value at which the request's time runs out: passed
        down to every device, step and pair (docs/exact.md §6.3)."""
        return self.started + self.time_limit_s

    def remaining_s(self) -> float:
        return self.time_limit_s - (time.perf_counter() - self.started)

    def cancelled(self) -> bool:
        return _is_set(self.cancel)

    def check(self, stage: str = "spans") -> None:
        """Raise `Cancelled` when cancelled, `BudgetExceeded` past the deadline."""
        if self.cancelled():
            raise Cancelled(f"{stage} cancelled")
        if self.remaining_s() <= 0:
            raise BudgetExceeded(
                f"time_limit_s = {self.time_limit_s:g} s ran out while computing the {stage}"
            )


def time_checkpoint(
    time_limit_s: float | None, checks: str, hint: str, cancel: CancelFlag | None = None
) -> Callable[[], None]:
    """A search's checkpoint: from this call on, past ``time_limit_s`` (None: never) it
    raises `BudgetExceeded` naming ``checks`` and what to lower (``hint``); once
    ``cancel`` is set (a worker's cancel flag), `Cancelled`."""
    started = time.perf_counter()

    def checkpoint() -> None:
        if cancel is not None and _is_set(cancel):
            raise Cancelled(f"the {checks} were cancelled")
        if time_limit_s is not None and time.perf_counter() - started > time_limit_s:
            raise BudgetExceeded(f"the {checks} need more than {time_limit_s:g} s; {hint}")

    return checkpoint


def finite_report(report: Any, path: str = "") -> Any:
    """`report` itself once every number in it is finite.

    The documents' magnitude cap (`cablespan.service.documents.check_magnitudes`) keeps every
    result finite; this is the last guard at the boundary, so that an overflow
    nobody foresaw is a named bad input rather than a JSON encoder failure (500).
    The C encoder checks first; only a report it refuses is walked, to name the field.
    """
    try:
        json.dumps(report, allow_nan=False)
        return report
    except (TypeError, ValueError):
        pass
    stack: list[tuple[Any, str]] = [(report, path)]
    while stack:
        value, where = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(
                "",
                f"the inputs are too large: the result overflows ({where} = {value!r}); "
                "use smaller coordinates or ranges",
            )
        if isinstance(value, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, f"{where}[{i}]") for i, v in enumerate(value))
    return report


# ------------------------------------------------------------------ spans


def spans(inp: SpansInput, budget: Budget | None = None) -> SpanSet:
    """The span polyhedra of `inp`, stopped by `budget` (Cancelled, BudgetExceeded)."""
    from cablespan.geometry.spans.span_set import compute_spans

    checkpoint = budget.check if budget is not None else None
    return compute_spans(
        inp.robot,
        inp.workspace,
        method=inp.method,
        samples=inp.samples,
        tolerances=inp.tolerances,
        checkpoint=checkpoint,
    )


def spans_json(inp: SpansInput, span_set: SpanSet) -> dict[str, Any]:
    """The spans JSON of `span_set`: `SpanSet.to_dict` and the input's ``notes``."""
    return {**span_set.to_dict(), "notes": list(inp.notes)}


def spans_report(
    inp: SpansInput,
    time_limit_s: float,
    progress: Progress | None = None,
    cancel: CancelFlag | None = None,
) -> dict[str, Any]:
    """The spans JSON (``cablespan spans --json``, ``POST /v1/spans``)."""
    budget = Budget(time_limit_s, cancel)
    result = finite_report(spans_json(inp, spans(inp, budget)))
    if progress is not None:
        progress({"stage": "spans", "elapsed_s": time.perf_counter() - budget.started})
    return result


# ------------------------------------------------------------------ verification


def verification_report(
    inp: VerifyInput,
    progress: Progress | None = None,
    cancel: CancelFlag | None = None,
    started: float | None = None,
    span_set: SpanSet | None = None,
    engine: PairEngine | None = None,
) -> dict[str, Any]:
    """Spans of the robot over the workspace, then each device, span or exact mode.

    ``span_set``: the spans of ``inp.spans`` computed earlier (a worker's prepared
    geometry, `cablespan.service.tasks`); computed here when None. ``engine``: where
    exact mode's pairs run (`verify_exact`'s; None: this process, as
    ``inp.exact_workers`` says), e.g. a Dask cluster's
    (`cablespan.geometry.exact.cluster.dask_engine`); the results do not depend on it.

    The time limit of ``inp.options`` covers everything from ``started`` (the
    `time.perf_counter` at which the caller began parsing): spans, all devices.
    Past it during the spans: `BudgetExceeded`; during the verification, the
    remaining pairs are ``undecided``. Returns the JSON of ``POST /v1/verify``;
    witness values are radians (revolute), metres (prismatic) or the keyframe
    parameter ``s``.
    """
    budget = Budget(inp.options.time_limit_s, cancel)
    if started is not None:
        budget.started = started
    t0 = time.perf_counter()
    span_set = spans(inp.spans, budget) if span_set is None else span_set
    t1 = time.perf_counter()
    if progress is not None:
        progress({"stage": "spans", "elapsed_s": t1 - budget.started})
    if inp.mode == "exact":
        rows, verdicts, count, pens, cut = _exact_rows(span_set, inp, budget, progress, engine)
        results = [_exact_result(name, pair, config) for name, pair, config in rows]
        for result, pen in zip(results, pens, strict=True):
            result["penetration"] = pen
        head: dict[str, Any] = {"mode": "exact", "clearance": inp.clearance}
        tail = {"nodes": count}
    else:
        rows, verdicts, count, cut = _span_rows(span_set, inp, budget, progress)
        results = [_result(name, pair, config) for name, pair, config in rows]
        head, tail = {}, {"queries": count}
    for result in results:
        result["interval_closed"] = bool(
            result["upper_m"] - result["lower_m"] <= inp.options.tolerance_m
        )
    notes = [*inp.spans.notes]
    notes += [f"{e.device.name}: {note}" for e in inp.devices for note in e.device.notes]
    extra: dict[str, Any] = {}
    if inp.admissible:
        extra["admissible"] = admissible_report(
            inp,
            inp.resolution_deg,
            inp.resolution_m,
            links=inp.admissible_links,
            budget=budget,
            span_set=span_set,
            progress=progress,
        )
    if inp.paving is not None:
        extra["paving"] = paving_report(inp, results, budget, progress)
    summary = _summary(rows, results, verdicts)
    summary["time_limited"] = bool(
        cut
        or any(
            item["time_limited"] for key in ("admissible", "paving") for item in extra.get(key, ())
        )
    )
    t2 = time.perf_counter()
    return finite_report(
        {
            **head,
            "results": results,
            "summary": summary,
            "notes": notes,
            **extra,
            "timing": {"spans_s": t1 - t0, "verify_s": t2 - t1, "total_s": t2 - budget.started},
            **tail,
        }
    )


def _span_options(inp: VerifyInput, budget: Budget) -> VerifyOptions:
    options = inp.options
    return VerifyOptions(
        tolerance_m=options.tolerance_m,
        safety_margin_m=options.safety_margin_m,
        max_nodes=options.max_nodes,
        time_limit_s=max(budget.remaining_s(), _MIN_TIME_S),
    )


def _span_rows(span_set: SpanSet, inp: VerifyInput, budget: Budget, progress: Progress | None):
    from cablespan.geometry.span_mode.search import VERDICTS, verify_spans

    rows: list[tuple[str, PairResult, tuple[str, ...]]] = []
    queries = 0
    cut = False  # whether the time cap cut a pair
    for k, entry in enumerate(inp.devices):

        def report(done: int, total: int, k: int = k) -> None:
            if budget.cancelled():
                raise Cancelled("verification cancelled")
            if progress is not None:
                progress(
                    {
                        "stage": "verify",
                        "device": k,
                        "pairs_done": done,
                        "pairs_total": total,
                        "elapsed_s": time.perf_counter() - budget.started,
                    }
                )

        if budget.cancelled():
            raise Cancelled("verification cancelled")
        verification = verify_spans(
            span_set, entry.sweep, _span_options(inp, budget), report, deadline=budget.deadline
        )
        queries += verification.queries
        cut = cut or verification.time_limited
        rows.extend((entry.device.name, p, verification.config_names) for p in verification.pairs)
    return rows, VERDICTS, queries, cut


def _exact_rows(
    span_set: SpanSet,
    inp: VerifyInput,
    budget: Budget,
    progress: Progress | None,
    engine: PairEngine | None = None,
):
    from cablespan.geometry.exact.search import VERDICTS, verify_exact
    from cablespan.geometry.span_mode.search import verify_spans

    rows: list[tuple[str, ExactPairResult, tuple[str, ...]]] = []
    pens: list[dict | None] = []
    nodes = 0
    cut = False  # whether the time cap cut a pair or span mode's pre-pass
    for k, entry in enumerate(inp.devices):

        def report(p: ExactProgress, k: int = k) -> None:
            if progress is not None:
                progress(
                    {
                        "stage": "exact",
                        "device": k,
                        "pairs_done": p.pair,
                        "pairs_total": p.pairs,
                        "cable": p.cable,
                        "link": p.link,
                        "nodes": p.nodes,
                        "lower_m": p.lower_m,
                        "upper_m": p.upper_m,
                        "elapsed_s": time.perf_counter() - budget.started,
                    }
                )

        if budget.cancelled():
            raise Cancelled("verification cancelled")

        def prepass_report(done: int, total: int, k: int = k) -> None:
            if progress is not None:
                progress(
                    {
                        "stage": "verify",
                        "device": k,
                        "pairs_done": done,
                        "pairs_total": total,
                        "elapsed_s": time.perf_counter() - budget.started,
                    }
                )

        # exact mode's pre-pass: span mode stops a pair once decided (docs/math.md §9)
        span = verify_spans(
            span_set,
            entry.sweep,
            _span_options(inp, budget),
            prepass_report,
            prepass=True,
            deadline=budget.deadline,
        )
        exact_options = ExactOptions(
            tolerance_m=inp.options.tolerance_m,
            safety_margin_m=inp.options.safety_margin_m,
            max_nodes=inp.exact_max_nodes,
            time_limit_s=max(budget.remaining_s(), _MIN_TIME_S),
            clearance=inp.clearance,
            workers=inp.exact_workers,
        )
        result = verify_exact(
            span_set,
            entry.sweep,
            exact_options,
            progress=report,
            cancel=budget.cancel,
            span=span,
            engine=engine,
            deadline=budget.deadline,
        )
        nodes += result.nodes
        cut = cut or result.time_limited
        rows.extend((entry.device.name, p, result.config_names) for p in result.pairs)
        pens.extend(_penetration(span_set, entry, p) for p in result.pairs)
    return rows, VERDICTS, nodes, pens, cut


def _penetration(span_set: SpanSet, entry: Any, pair: ExactPairResult) -> dict | None:
    """For a collision: how far the cable must move to clear the link's hull at the
    witness (cablespan.geometry.design.penetration, docs/designer.md §3); None otherwise."""
    if pair.verdict != "collision":
        return None
    from cablespan.geometry.design.penetration import penetration

    robot = span_set.robot
    i = robot.names.index(pair.cable)
    ell = [lk.name for lk in entry.device.links].index(pair.link)
    w = pair.witness
    rot = robot.euler.matrices(np.asarray(w.angles_rad, dtype=float)[None])[0]
    a = rot.T @ (robot.base_anchors[i] - w.position_m)
    tf = entry.sweep.link_transforms(np.asarray(w.config, dtype=float)[None])[0, ell]
    hull = entry.device.links[ell].hull_vertices @ tf[:3, :3].T + tf[:3, 3]
    depth, direction = penetration(robot.platform_anchors[i], a, hull)
    return {
        "depth_m": depth,
        "direction": [float(v) for v in direction],
        "clear_by_m": depth + float(pair.margin_m),
    }


def _summary(rows: list, results: list[dict[str, Any]], verdicts: Sequence[str]) -> dict[str, Any]:
    """Worst pair (smallest lower bound above its margin), minimum clearance and
    verdict counts, shared by span and exact mode.

    ``clearance`` is the true minimum distance over all pairs, independent of the
    margin: it lies in [min of the lower bounds, min of the upper bounds] (each
    pair's minimum is in its own interval, so the minimum over pairs is at least
    the smallest lower and at most the smallest upper). The pair and witness are
    those of the smallest upper bound, where a distance that small is attained.
    ``min_clearance_m`` is its lower end. ``widest_undecided_m`` is the widest
    interval (upper − lower) of an undecided pair, 0 when none is: an undecided
    pair's clearance is known to within that around its margin (docs/exact.md §5).
    """
    worst_name, worst, _ = min(rows, key=lambda r: (r[1].lower_m - r[1].margin_m, r[1].upper_m))
    k_best = min(range(len(results)), key=lambda k: (results[k]["upper_m"], results[k]["lower_m"]))
    best = results[k_best]
    lower = min(r["lower_m"] for r in results)
    return {
        "clearance": {
            "lower_m": lower,
            "upper_m": best["upper_m"],
            "device": best["device"],
            "cable": best["cable"],
            "link": best["link"],
            "witness": best["witness"],
        },
        "intervals_not_closed": sum(not r["interval_closed"] for r in results),
        "worst": {
            "device": worst_name,
            "cable": worst.cable,
            "link": worst.link,
            "lower_m": worst.lower_m,
            "upper_m": worst.upper_m,
        },
        "min_clearance_m": min(r["lower_m"] for r in results),
        "widest_undecided_m": max(
            (r["upper_m"] - r["lower_m"] for r in results if r["verdict"] == "undecided"),
            default=0.0,
        ),
        "unreached_pairs": sum(not r[1].reached for r in rows),
        "verdicts": {v: sum(r["verdict"] == v for r in results) for v in verdicts},
    }


def _result(device: str, pair: PairResult, config_names: tuple[str, ...]) -> dict[str, Any]:
    return {
        "device": device,
        "cable": pair.cable,
        "link": pair.link,
        "verdict": pair.verdict,
        "lower_m": float(pair.lower_m),
        "upper_m": float(pair.upper_m),
        "margin_m": float(pair.margin_m),
        "witness": {n: float(v) for n, v in zip(config_names, pair.witness, strict=True)},
        "nearest_span": None
        if pair.nearest_span is None
        else [float(v) for v in pair.nearest_span],
        "nearest_link": None
        if pair.nearest_link is None
        else [float(v) for v in pair.nearest_link],
        "nodes": int(pair.nodes),
        "queries": int(pair.queries),
        "stop_reason": pair.stop_reason,
    }


def _exact_result(
    device: str, pair: ExactPairResult, config_names: tuple[str, ...]
) -> dict[str, Any]:
    w = pair.witness
    return {
        "device": device,
        "cable": pair.cable,
        "link": pair.link,
        "verdict": pair.verdict,
        "lower_m": float(pair.lower_m),
        "upper_m": float(pair.upper_m),
        "margin_m": float(pair.margin_m),
        "span_verdict": pair.span_verdict,
        "span_lower_m": float(pair.span_lower_m),
        "witness": {
            "position_m": [float(v) for v in w.position_m],
            "angles_deg": [float(v) for v in w.angles_deg],
            "angles_rad": [float(v) for v in w.angles_rad],
            "config": {n: float(v) for n, v in zip(config_names, w.config, strict=True)},
            "distance_m": float(w.distance_m),
            "cable_point_platform": [float(v) for v in w.cable_platform],
            "link_point_platform": [float(v) for v in w.link_platform],
            "cable_point_base": [float(v) for v in w.cable_base],
            "link_point_base": [float(v) for v in w.link_base],
        },
        "nodes": int(pair.nodes),
        "closed": bool(pair.closed),
        "interval_status": pair.interval_status,
        "stop_reason": pair.stop_reason,
        "witness_kind": pair.witness_kind,
    }


def admissible_report(
    inp: VerifyInput,
    resolution_deg: float,
    resolution_m: float = default("resolution_m"),
    links: tuple[str, ...] | None = None,
    budget: Budget | None = None,
    span_set: SpanSet | None = None,
    progress: Progress | None = None,
) -> list:
    """Admissible joint ranges of every device (cablespan.geometry.design.admissible), as JSON,
    within
    what is left of the request's time (``budget``; the whole time limit without one),
    on the verification's spans when given.

    Each item: ``{"device", "link", "joint", "kind", "cells", "ranges": [{"lower_m",
    "upper_m", "lower_deg", "upper_deg", "status", "cables", "witnesses"}]}``; values
    are radians/metres in ``lower_m``/``upper_m`` (named for the schema: metres for a
    prismatic joint, radians for a revolute one) and degrees in ``*_deg``.
    ``progress`` receives ``{"stage": "admissible", "pairs_done", "pairs_total",
    "device", "elapsed_s"}``: the (link, joint) items analysed of a device's.
    """
    import math

    from cablespan.geometry.design.admissible import admissible_ranges
    from cablespan.geometry.model.sweep import JointSweep

    budget = budget if budget is not None else Budget(inp.options.time_limit_s)
    span_set = spans(inp.spans, budget) if span_set is None else span_set
    remaining = max(budget.remaining_s(), _MIN_TIME_S)
    out = []
    options = ExactOptions(
        tolerance_m=inp.options.tolerance_m,
        safety_margin_m=inp.options.safety_margin_m,
        max_nodes=min(inp.exact_max_nodes, ADMISSIBLE_CELL_NODES),
        time_limit_s=remaining,
    )
    for k, entry in enumerate(inp.devices):
        if not isinstance(entry.sweep, JointSweep):
            continue

        def report(done: int, total: int, k: int = k) -> None:
            if progress is not None:
                progress(
                    {
                        "stage": "admissible",
                        "device": k,
                        "pairs_done": done,
                        "pairs_total": total,
                        "elapsed_s": time.perf_counter() - budget.started,
                    }
                )

        for adm in admissible_ranges(
            span_set,
            entry.sweep,
            math.radians(resolution_deg),
            resolution_m,
            options,
            time_limit_s=max(budget.remaining_s(), _MIN_TIME_S),
            links=links,
            progress=report,
        ):
            out.append(
                {
                    "device": entry.device.name,
                    "link": adm.link,
                    "joint": adm.joint,
                    "kind": adm.kind,
                    "cells": adm.cells,
                    "time_limited": adm.time_limited,
                    "ranges": [
                        {
                            "lower_m": r.lower,
                            "upper_m": r.upper,
                            "lower_deg": math.degrees(r.lower),
                            "upper_deg": math.degrees(r.upper),
                            "status": r.status,
                            "cables": list(r.cables),
                            "witnesses": [_witness_json(w) for w in r.witnesses],
                        }
                        for r in adm.ranges
                    ],
                }
            )
    return out


def _witness_json(w: Any) -> dict[str, Any]:
    """A `cablespan.geometry.exact.search.Witness` as the JSON of admissible ranges and pavings."""
    return {
        "position_m": [float(v) for v in w.position_m],
        "angles_deg": [float(v) for v in w.angles_deg],
        "config": [float(v) for v in w.config],
        "distance_m": float(w.distance_m),
    }


def paving_report(
    inp: VerifyInput,
    results: list[dict[str, Any]],
    budget: Budget,
    progress: Progress | None = None,
) -> list:
    """The workspace paving (`cablespan.geometry.design.paving.pave`) of every pair that collides
    (exact
    mode's ``collision``, span mode's ``contact``), or of the pairs that
    ``inp.paving.pairs`` names, within what is left of the request's time.

    Each item: ``{"device", "cable", "link", "complete", "fractions": {"clear",
    "collision", "undecided"}, "boxes": [{"position_min_m", "position_max_m",
    "angles_min_deg", "angles_max_deg", "status", "witness"}]}``; a collision box's
    witness is a pose inside it, else null. ``progress`` receives ``{"stage":
    "paving", "pairs_done", "pairs_total", "item", "elapsed_s"}``: the boxes decided
    of those decided or queued of pair ``item`` ("cable × link").
    """
    from cablespan.geometry.design.paving import pave
    from cablespan.geometry.model.sweep import JointSweep

    opts = inp.paving
    options = ExactOptions(
        tolerance_m=inp.options.tolerance_m,
        safety_margin_m=inp.options.safety_margin_m,
        max_nodes=min(inp.exact_max_nodes, PAVING_BOX_NODES),
        time_limit_s=inp.options.time_limit_s,
    )
    if opts.pairs is not None:
        wanted = list(opts.pairs)
        known = {(r["cable"], r["link"]) for r in results}
        for k, pair in enumerate(wanted):
            if pair not in known:
                raise InputError(
                    f"paving_pairs[{k}]",
                    f"= {list(pair)} is not a (cable, link) pair of this verification",
                )
    out = []
    for entry in inp.devices:
        if not isinstance(entry.sweep, JointSweep):
            continue
        rows = [r for r in results if r["device"] == entry.device.name]
        if opts.pairs is None:
            pairs = [(r["cable"], r["link"]) for r in rows if r["verdict"] in PAVED_VERDICTS]
        else:
            names = {(r["cable"], r["link"]) for r in rows}
            pairs = [p for p in opts.pairs if p in names]
        for cable, link in pairs:

            def report(done: int, known: int, item: str = f"cable {cable} × {link}") -> None:
                if progress is not None:
                    progress(
                        {
                            "stage": "paving",
                            "pairs_done": done,
                            "pairs_total": known,
                            "item": item,
                            "elapsed_s": time.perf_counter() - budget.started,
                        }
                    )

            paving = pave(
                inp.spans.robot,
                inp.spans.workspace,
                entry.sweep,
                cable,
                link,
                opts.resolution_m,
                math.radians(opts.resolution_deg),
                options,
                max_boxes=opts.max_boxes,
                time_limit_s=max(budget.remaining_s(), _MIN_TIME_S),
                progress=report,
            )
            boxes = [
                {
                    "position_min_m": box.lo[:3].tolist(),
                    "position_max_m": box.hi[:3].tolist(),
                    "angles_min_deg": np.rad2deg(box.lo[3:]).tolist(),
                    "angles_max_deg": np.rad2deg(box.hi[3:]).tolist(),
                    "status": box.status,
                    "witness": None if box.witness is None else _witness_json(box.witness),
                }
                for box in paving.boxes
            ]
            out.append(
                {
                    "device": entry.device.name,
                    "cable": cable,
                    "link": link,
                    "complete": paving.complete,
                    "time_limited": paving.time_limited,
                    "fractions": paving.fractions,
                    "boxes": boxes,
                }
            )
    return out


def scene_glb(inp: VerifyInput, report: dict[str, Any]) -> bytes:
    """One GLB of the scene at the witness of ``report["summary"]["clearance"]``
    (the pair attaining the minimum clearance), platform frame, in metres (glTF's
    unit).

    Named nodes: ``span_<cable>`` (each span polyhedron), ``link_<name>`` (each link
    of that device at the witness configuration) and ``cable_<cable>`` (each cable
    at the witness pose, a triangular prism of the cable's radius, at least 1 mm).
    Exact mode's witness carries its pose; span mode's carries a configuration
    only, and the cables are drawn at the workspace's centre pose.
    """
    from cablespan.geometry.io.mesh_files import export_scene

    span_set = spans(inp.spans)
    best = report["summary"]["clearance"]
    entry = next(e for e in inp.devices if e.device.name == best["device"])
    witness = best["witness"]
    names = list(entry.sweep.names)
    if "config" in witness:  # exact mode
        q = np.array([witness["config"][n] for n in names], dtype=float)
        position = np.asarray(witness["position_m"], dtype=float)
        angles = np.asarray(witness["angles_rad"], dtype=float)
    else:
        q = np.array([witness[n] for n in names], dtype=float)
        ws = inp.spans.workspace
        position = 0.5 * (ws.position_min + ws.position_max)
        angles = ws.angle_center
    nodes = []
    robot = span_set.robot
    for i, poly in enumerate(span_set.polyhedra):
        nodes.append((f"span_{robot.names[i]}", poly.vertices, poly.triangles()))
    tfs = entry.sweep.link_transforms(q[None])[0]
    for link, tf in zip(entry.device.links, tfs, strict=True):
        nodes.append(
            (f"link_{link.name}", link.vertices @ tf[:3, :3].T + tf[:3, 3], link.triangles)
        )
    rot = robot.euler.matrices(angles[None])[0]
    for i, name in enumerate(robot.names):
        b = robot.platform_anchors[i]
        a = rot.T @ (robot.base_anchors[i] - position)
        nodes.append((f"cable_{name}", *_prism(b, a, max(float(robot.radii[i]), 1e-3))))
    return export_scene(nodes)


def _prism(b: np.ndarray, a: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed triangular prism of circumradius ``radius`` around segment b → a."""
    u = a - b
    u = u / np.linalg.norm(u)
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    ring = [radius * (np.cos(t) * e1 + np.sin(t) * e2) for t in (0.0, 2.1, 4.2)]
    v = np.array([b + r for r in ring] + [a + r for r in ring])
    t = np.array(
        [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]
    )
    return v, t


# Task kind -> use case, for an executor (service.executor) running tasks by name.
USECASES: dict[str, Callable[..., dict[str, Any]]] = {
    "spans": spans_report,
    "verify": verification_report,
}
