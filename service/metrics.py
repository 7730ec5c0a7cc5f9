"""Prometheus metrics of the service, served at ``GET /metrics`` (prometheus-client).

One `Metrics` per app, in its own registry (``app.state.metrics``), so that several
apps in one process (tests) do not share counters:

* ``cablespan_http_request_duration_seconds{method, route, status}``: request latency
  (histogram), by route template (``/v1/jobs/{id}``), never the raw path;
* ``cablespan_verifications_total{mode, verdict}``: verification reports by their
  overall verdict (the worst pair: collision or contact, else undecided, else clear),
  and ``cablespan_verification_pairs_total{mode, verdict}`` by pair;
* ``cablespan_task_duration_seconds{kind, outcome}``: executor task durations, inline
  work and jobs alike (outcome ``succeeded``, ``failed``, ``cancelled``, ``crashed``);
* ``cablespan_queue_depth``, ``cablespan_workers``, ``cablespan_workers_busy`` (gauges)
  and ``cablespan_worker_restarts_total``, ``cablespan_worker_crashes_total`` (counters:
  they only grow over the server's life): read from the executor at scrape time;
* ``cablespan_tenant_stored_bytes{tenant}`` (gauge): the bytes each tenant stores, as
  its byte quota counts them (`cablespan.service.store.Store.stored_bytes`), and
  ``cablespan_tenant_stored_bytes_quota``, that quota: read from the store at scrape
  time (one grouped query);
* ``process_cpu_seconds_total``, ``process_resident_memory_bytes``,
  ``process_open_fds``, ``process_start_time_seconds`` (and the virtual memory and fd
  limit): the server process, from /proc (prometheus-client's process collector; absent
  where /proc is not).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Histogram,
    ProcessCollector,
    generate_latest,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

log = logging.getLogger("cablespan.metrics")

# Request latency buckets, seconds: span-mode verifications take milliseconds, exact
# runs up to the time limit (120 s).
LATENCY_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120)
# Worst verdict first: a report's overall verdict is the first of these it contains.
VERDICT_ORDER = ("collision", "contact", "undecided", "clear")


class Metrics:
    """The metrics of one app (see the module docstring)."""

    def __init__(self, executor_stats: Callable[[], Mapping[str, int]] | None = None) -> None:
        self.registry = CollectorRegistry()
        self.request_latency = Histogram(
            "cablespan_http_request_duration_seconds",
            "HTTP request latency, by method, route template and status.",
            ("method", "route", "status"),
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self.verifications = Counter(
            "cablespan_verifications",
            "Verification reports by mode and overall (worst) verdict.",
            ("mode", "verdict"),
            registry=self.registry,
        )
        self.verification_pairs = Counter(
            "cablespan_verification_pairs",
            "Verified (cable, link) pairs by mode and verdict.",
            ("mode", "verdict"),
            registry=self.registry,
        )
        self.task_duration = Histogram(
            "cablespan_task_duration_seconds",
            "Executor task durations (inline work and jobs), by kind and outcome.",
            ("kind", "outcome"),
            buckets=LATENCY_BUCKETS_S,
            registry=self.registry,
        )
        self._stats = executor_stats or (lambda: {})
        self.registry.register(ExecutorCollector(lambda: self._stats()))
        ProcessCollector(registry=self.registry)

    def use_store(self, stored_bytes: Callable[[], Mapping[str, int]], quota: int) -> None:
        """Read the tenants' stored bytes from `stored_bytes` (tenant name -> bytes)
        at scrape time; ``quota`` is their limit, each."""
        self.registry.register(StorageCollector(stored_bytes, quota))

    def use_executor(self, executor_stats: Callable[[], Mapping[str, int]]) -> None:
        """Read the executor gauges from `executor_stats` (its ``stats`` method)."""
        self._stats = executor_stats

    def observe_request(self, method: str, route: str, status: int, duration_s: float) -> None:
        self.request_latency.labels(method, route, str(status)).observe(duration_s)

    def observe_task(self, kind: str, outcome: str, duration_s: float) -> None:
        self.task_duration.labels(kind, outcome).observe(duration_s)

    def observe_report(self, report: Mapping[str, Any]) -> None:
        """Count one verification report (the JSON of ``POST /v1/verify``)."""
        mode = str(report.get("mode", "span"))
        counts = report.get("summary", {}).get("verdicts", {})
        for verdict, count in counts.items():
            if count:
                self.verification_pairs.labels(mode, verdict).inc(count)
        overall = next((v for v in VERDICT_ORDER if counts.get(v)), "none")
        self.verifications.labels(mode, overall).inc()

    def exposition(self) -> tuple[bytes, str]:
        """The text exposition format and its content type."""
        return generate_latest(self.registry), CONTENT_TYPE_LATEST


# The executor's figures: (metric name, stats key, help). Gauges go up and down; counters
# only grow (a counter's exposed name ends in _total, prometheus-client adds it).
EXECUTOR_GAUGES = (
    ("cablespan_queue_depth", "queued", "Tasks waiting for a worker."),
    ("cablespan_workers", "workers", "Worker processes alive."),
    ("cablespan_workers_busy", "running", "Worker processes running a task."),
)
EXECUTOR_COUNTERS = (
    ("cablespan_worker_restarts", "restarts", "Workers replaced (crash, kill) since start."),
    ("cablespan_worker_crashes", "crashes", "Workers that died running a task since start."),
)


class ExecutorCollector(Collector):
    """The executor's gauges and counters, read from its ``stats()`` at scrape time."""

    def __init__(self, stats: Callable[[], Mapping[str, int]]) -> None:
        self._stats = stats

    def collect(self) -> Iterator[Metric]:
        stats = self._stats()
        for name, key, text in EXECUTOR_GAUGES:
            yield GaugeMetricFamily(name, text, value=float(stats.get(key, 0)))
        for name, key, text in EXECUTOR_COUNTERS:
            yield CounterMetricFamily(name, text, value=float(stats.get(key, 0)))


class StorageCollector(Collector):
    """Each tenant's stored bytes and the byte quota, read at scrape time."""

    def __init__(self, stored_bytes: Callable[[], Mapping[str, int]], quota: int) -> None:
        self._stored_bytes = stored_bytes
        self._quota = quota

    def collect(self) -> Iterator[Metric]:
        used = GaugeMetricFamily(
            "cablespan_tenant_stored_bytes",
            "Bytes each tenant stores, as its byte quota counts them.",
            labels=("tenant",),
        )
        try:
            stored = self._stored_bytes()
        except Exception:  # the database is away: no sample, and /metrics still answers
            log.warning("stored bytes not read for /metrics", exc_info=True)
            stored = {}
        for tenant, n in stored.items():
            used.add_metric((tenant,), float(n))
        yield used
        yield GaugeMetricFamily(
            "cablespan_tenant_stored_bytes_quota",
            "Bytes a tenant may store (max_stored_bytes_per_tenant).",
            value=float(self._quota),
        )
