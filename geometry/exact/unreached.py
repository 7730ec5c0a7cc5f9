"""Exact mode's pairs that a spent time cap leaves unreached (docs/exact.md §6.3).

When the request's deadline has passed before a device's exact search starts, its
pairs are reported without a search, each with a certified interval: below, span
mode's lower bound when span mode's pre-pass reached the pair (a certified bound of
the span–link distance, which no cable position undercuts), else 0; above, the exact
distance at the centre pose (`cablespan.geometry.span_mode.unreached.centre_measures`),
attained at its witness. A pair that span mode proved clear keeps that verdict, as
the search would (stop_reason "span"); the others stop with "time".
"""

from __future__ import annotations

import time

import numpy as np
from cablespan.geometry.exact.results import ExactPairResult, ExactVerification, Witness
from cablespan.geometry.model.sweep import Sweep
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.results import Verification
from cablespan.geometry.span_mode.unreached import CentreMeasure, centre_measures
from cablespan.geometry.spans.span_set import SpanSet


def unreached_exact(
    spans: SpanSet,
    sweep: Sweep,
    options: ExactOptions,
    span: Verification,
    started: float | None = None,
) -> ExactVerification:
    """Every pair of ``span`` (span mode's pre-pass of the same inputs, reached or
    not) as an `ExactPairResult` without a search: lower bound span mode's (or 0),
    upper bound the distance at the centre pose, verdict from the bounds."""
    start = time.perf_counter() if started is None else started
    robot = spans.robot
    measures = centre_measures(spans, sweep)
    links = [link.name for link in sweep.device.links]
    results = []
    for pair in span.pairs:
        i = robot.names.index(pair.cable)
        m = measures[i][links.index(pair.link)]
        witness = _witness(m)
        upper = float(m.distance_m)
        lower = min(max(float(pair.lower_m), 0.0), upper)
        margin = float(robot.radii[i]) + options.safety_margin_m
        if upper <= margin:
            verdict = "collision"
        elif lower > margin:
            verdict = "clear"
        else:
            verdict = "undecided"
        span_clear = pair.verdict == "clear" and not options.clearance
        closed = bool(upper - lower <= options.tolerance_m)
        results.append(
            ExactPairResult(
                cable=pair.cable,
                link=pair.link,
                verdict=verdict,
                lower_m=lower,
                upper_m=upper,
                margin_m=margin,
                witness=witness,
                span_verdict=pair.verdict,
                span_lower_m=float(pair.lower_m),
                nodes=0,
                elapsed_s=0.0,
                closed=closed,
                interval_status="closed" if closed else "open",
                stop_reason="span" if span_clear else "time",
                witness_kind="collision" if verdict == "collision" else "closest_found",
                reached=span_clear,
            )
        )
    return ExactVerification(
        pairs=tuple(results),
        config_names=tuple(sweep.names),
        elapsed_s=time.perf_counter() - start,
        nodes=0,
        span=span,
        options=options,
    )


def _witness(m: CentreMeasure) -> Witness:
    cable = np.array(m.cable_platform, dtype=np.float64)
    link = np.array(m.link_platform, dtype=np.float64)
    return Witness(
        position_m=np.array(m.position_m, dtype=np.float64),
        angles_rad=np.array(m.angles_rad, dtype=np.float64),
        config=np.array(m.config, dtype=np.float64),
        distance_m=float(m.distance_m),
        cable_platform=cable,
        link_platform=link,
        cable_base=m.position_m + m.rotation @ cable,
        link_base=m.position_m + m.rotation @ link,
    )
