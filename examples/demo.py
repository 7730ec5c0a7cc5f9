"""The README's main command (``make run``): CoGiRo and the stabilizer, end to end.

1. starts the real service (``uvicorn cablespan.service.app:app``) on loopback, with
   ``CABLESPAN_AUTH=off`` and a temporary data directory;
2. through `cablespan.client.Client`: the certified spans, then the stabilizer in span
   mode, then in exact mode for the pairs span mode leaves as contacts (a stored
   verification followed to its end when the server has ``/v1/verifications``, else
   the one-shot ``POST /v1/verify``);
3. prints one row per cable: the links whose span it enters, and the exact verdict
   and certified clearance [lower, upper] of its closest link, with the witness pose;
4. writes the HTML report and the PNG figures (spans, clearance chart) and says where;
5. stops the service.

Usage: ``python examples/demo.py [--out DIR]`` (default ``out/demo``).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from cablespan.service.documents import default_robot_dict
from cablespan.service.report.figures import clearance_figure, spans_figure
from cablespan.service.report.headline import by_severity
from cablespan.service.report.html import embedded_json
from cablespan.service.report.scene import placed_links

from cablespan.client import ApiError, Client, Report, device_document
from cablespan.loaders import stabilizer

REPO = Path(__file__).resolve().parents[1]
STARTUP_TIMEOUT_S = 60.0
SEVERITY = {"collision": 0, "undecided": 1, "contact": 2, "clear": 3}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Service:
    """The real service in a subprocess, on 127.0.0.1 and a free port."""

    def __init__(self, data_dir: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "CABLESPAN_AUTH": "off", "CABLESPAN_DATA_DIR": str(data_dir)}
        self.log = (data_dir / "cablespan.service.log").open("wb")
        self.process = subprocess.Popen(
            [
                *(sys.executable, "-m", "uvicorn", "cablespan.service.app:app"),
                *("--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"),
            ],
            cwd=REPO,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )

    def wait_ready(self) -> None:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the service exited with code {self.process.returncode}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"the service did not answer /healthz within {STARTUP_TIMEOUT_S} s")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.close()


def _has_stored_verifications(api: Client) -> bool:
    try:
        api.request("GET", "/v1/verifications")
    except ApiError as exc:
        if exc.status in (404, 405):
            return False
        raise
    return True


def cable_table(span_report: Report, exact_report: dict[str, Any]) -> str:
    """One row per cable: span contacts, and the exact verdict and clearance of its
    closest link (the smallest certified lower bound), with the witness pose."""
    cables: list[str] = []
    for r in exact_report["results"]:
        if r["cable"] not in cables:
            cables.append(r["cable"])
    head = ["cable", "span contacts", "exact", "closest", "lower mm", "upper mm", "witness pose"]
    rows = []
    for cable in cables:
        contacts = [r.link for r in span_report.having("contact") if r.cable == cable]
        mine = [r for r in exact_report["results"] if r["cable"] == cable]
        worst = min(mine, key=lambda r: (SEVERITY[r["verdict"]], r["lower_m"]))
        w = worst["witness"]
        pose = (
            "p=("
            + ", ".join(f"{v * 1e3:.0f}" for v in w["position_m"])
            + ") mm θ=("
            + ", ".join(f"{v:.1f}" for v in w["angles_deg"])
            + ")°"
        )
        rows.append(
            [
                cable,
                ", ".join(contacts) or "-",
                worst["verdict"],
                worst["link"],
                f"{worst['lower_m'] * 1e3:.3f}",
                f"{worst['upper_m'] * 1e3:.3f}",
                pose,
            ]
        )
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(head)]
    right = {4, 5}

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.rjust(w) if k in right else c.ljust(w)
            for k, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    return "\n".join([line(head), *(line(r) for r in rows)])


def run(out: Path) -> dict[str, Path]:
    """The whole demo; returns the files written."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cablespan-demo-") as data_dir:
        service = Service(Path(data_dir))
        try:
            service.wait_ready()
            print(f"service started on {service.url} (auth off, data in {data_dir})")
            with Client(service.url) as api:
                return _session(api, out)
        finally:
            service.stop()
            print("service stopped")


def _session(api: Client, out: Path) -> dict[str, Path]:
    robot = default_robot_dict()
    device = device_document()  # the stabilizer, meshes inlined as base64
    started = time.perf_counter()
    spans = api.compute_spans()
    print(
        f"spans: {spans.robot}, {len(spans.spans)} cables, {spans.method} "
        f"(certified: {'yes' if spans.certified else 'no'}), {spans.nodes} nodes"
    )
    span_report = api.verify(devices=[device])
    counts = span_report.verdicts
    print(
        f"span mode: {counts['clear']} clear, {counts['contact']} contact, "
        f"{counts['undecided']} undecided"
    )
    stored = _has_stored_verifications(api)
    if stored:
        result = api.create_verification(devices=[device], mode="exact")
        exact_report = result.report or {}
        html = api.verification_html(result.id)
        where = f"stored verification {result.id}"
    else:
        # One computation: the HTML report embeds its verification JSON.
        html = api.verify_html(devices=[device], mode="exact")
        exact_report = embedded_json(html, "report-data")
        where = "POST /v1/verify"
    counts = exact_report["summary"]["verdicts"]
    print(
        f"exact mode ({where}): {counts['collision']} collision, {counts['clear']} clear, "
        f"{counts['undecided']} undecided; {exact_report.get('nodes', 0)} nodes"
    )
    print()
    print(cable_table(span_report, exact_report))
    print()
    files = {
        "report": out / "report.html",
        "spans": out / "spans.png",
        "clearance": out / "clearance.png",
    }
    files["report"].write_text(html, encoding="utf-8")
    anchors = [c["platform_anchor"] for c in robot["cables"]]
    # The spans around the stabilizer at the worst pair's witness (the report's headline).
    worst = exact_report["results"][by_severity(exact_report["results"])[0]]
    links = placed_links(stabilizer().sweep, worst["witness"]["config"])
    pair = (worst["cable"], worst["link"])
    files["spans"].write_bytes(spans_figure(spans.raw, anchors, links, pair))
    files["clearance"].write_bytes(clearance_figure(exact_report))
    print(f"HTML report (open it in a browser, works offline): {files['report']}")
    print(f"spans figure (PNG):    {files['spans']}")
    print(f"clearance chart (PNG): {files['clearance']}")
    print(f"done in {time.perf_counter() - started:.1f} s")
    return files


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "demo", help="output folder")
    args = parser.parse_args(argv)
    run(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
