"""The two use cases of cablespan, shared by the HTTP routes, the CLI and workers.

`spans` / `spans_report` and `verification_report` take the frozen inputs of
`service.documents` and return the core's result or its JSON report. Both run under
one `Budget`: a deadline covering the whole request (the span computation
included) and an optional ``cancel`` flag, checked at every level of the span
enclosure and at every node of the verification. ``progress`` receives dicts
``{"stage", "pairs_done", "pairs_total", "nodes", "lower_m", "upper_m",
"elapsed_s", ...}`` (the job progress of the REST contract).

`USECASES` maps a task kind (``"spans"``, ``"verify"``) to its function, for an
executor running tasks in worker processes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from geometry.errors import BudgetExceeded, Cancelled, InputError
from geometry.options import ExactOptions, VerifyOptions
from service.documents import SpansInput, VerifyInput

if TYPE_CHECKING:
    from geometry.exact import ExactPairResult, ExactProgress
    from geometry.spans import SpanSet
    from geometry.verify import PairResult

CancelFlag = Callable[[], bool] | Any  # a callable, or anything with is_set() (an Event)
Progress = Callable[[dict[str, Any]], None]
# Smallest time budget handed to a later device once the request's budget is spent:
# it then reports "undecided" pairs instead of failing.
_MIN_TIME_S = 1e-3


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


def finite_report(report: Any, path: str = "") -> Any:
    """`report` itself once every number in it is finite.

    The documents' magnitude cap (`service.documents.check_magnitudes`) keeps every
    result finite; this is the last guard at the boundary, so that an overflow
    nobody foresaw is a named bad input rather than a JSON encoder failure (500).
    """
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
    from geometry.spans import compute_spans

    checkpoint = budget.check if budget is not None else None
    return compute_spans(
        inp.robot,
        inp.workspace,
        method=inp.method,
        samples=inp.samples,
        tolerances=inp.tolerances,
        checkpoint=checkpoint,
    )


def spans_report(
    inp: SpansInput,
    time_limit_s: float,
    progress: Progress | None = None,
    cancel: CancelFlag | None = None,
) -> dict[str, Any]:
    """The spans JSON (``cablespan spans --json``, ``POST /v1/spans``)."""
    budget = Budget(time_limit_s, cancel)
    result = finite_report(spans(inp, budget).to_dict())
    if progress is not None:
        progress({"stage": "spans", "elapsed_s": time.perf_counter() - budget.started})
    return result


# ------------------------------------------------------------------ verification


def verification_report(
    inp: VerifyInput,
    progress: Progress | None = None,
    cancel: CancelFlag | None = None,
    started: float | None = None,
) -> dict[str, Any]:
    """Spans of the robot over the workspace, then each device, span or exact mode.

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
    span_set = spans(inp.spans, budget)
    t1 = time.perf_counter()
    if progress is not None:
        progress({"stage": "spans", "elapsed_s": t1 - budget.started})
    if inp.mode == "exact":
        rows, verdicts, count = _exact_rows(span_set, inp, budget, progress)
        results = [_exact_result(name, pair, config) for name, pair, config in rows]
        head: dict[str, Any] = {"mode": "exact", "clearance": inp.clearance}
        tail = {"nodes": count}
    else:
        rows, verdicts, count = _span_rows(span_set, inp, budget, progress)
        results = [_result(name, pair, config) for name, pair, config in rows]
        head, tail = {}, {"queries": count}
    t2 = time.perf_counter()
    return finite_report(
        {
            **head,
            "results": results,
            "summary": _summary(rows, results, verdicts),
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
    from geometry.verify import VERDICTS, verify_spans

    rows: list[tuple[str, PairResult, tuple[str, ...]]] = []
    queries = 0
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
        verification = verify_spans(span_set, entry.sweep, _span_options(inp, budget), report)
        queries += verification.queries
        rows.extend((entry.device.name, p, verification.config_names) for p in verification.pairs)
    return rows, VERDICTS, queries


def _exact_rows(span_set: SpanSet, inp: VerifyInput, budget: Budget, progress: Progress | None):
    from geometry.exact import VERDICTS, verify_exact
    from geometry.verify import verify_spans

    rows: list[tuple[str, ExactPairResult, tuple[str, ...]]] = []
    nodes = 0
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
        span = verify_spans(span_set, entry.sweep, _span_options(inp, budget))
        exact_options = ExactOptions(
            tolerance_m=inp.options.tolerance_m,
            safety_margin_m=inp.options.safety_margin_m,
            max_nodes=inp.exact_max_nodes,
            time_limit_s=max(budget.remaining_s(), _MIN_TIME_S),
            clearance=inp.clearance,
        )
        result = verify_exact(
            span_set, entry.sweep, exact_options, progress=report, cancel=budget.cancel, span=span
        )
        nodes += result.nodes
        rows.extend((entry.device.name, p, result.config_names) for p in result.pairs)
    return rows, VERDICTS, nodes


def _summary(rows: list, results: list[dict[str, Any]], verdicts: Sequence[str]) -> dict[str, Any]:
    """Worst pair (smallest lower bound above its margin), minimum clearance and
    verdict counts, shared by span and exact mode."""
    worst_name, worst, _ = min(rows, key=lambda r: (r[1].lower_m - r[1].margin_m, r[1].upper_m))
    return {
        "worst": {
            "device": worst_name,
            "cable": worst.cable,
            "link": worst.link,
            "lower_m": worst.lower_m,
            "upper_m": worst.upper_m,
        },
        "min_clearance_m": min(r["lower_m"] for r in results),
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
        "nearest_span": [float(v) for v in pair.nearest_span],
        "nearest_link": [float(v) for v in pair.nearest_link],
        "nodes": int(pair.nodes),
        "queries": int(pair.queries),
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


# Task kind -> use case, for an executor (service.executor) running tasks by name.
USECASES: dict[str, Callable[..., dict[str, Any]]] = {
    "spans": spans_report,
    "verify": verification_report,
}
