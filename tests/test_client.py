"""`cablespan.client.Client` against a real uvicorn on loopback, and the public package.

The client's answers are compared with the library computing the same thing in this
process (spans, verdicts), errors are checked for the field they name, and the HTML
report travels over HTTP intact.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import httpx
import pytest
from cablespan.geometry.options import VerifyOptions
from cablespan.service.documents import SpansInput, VerifyInput
from cablespan.service.usecases import verification_report

import cablespan
from cablespan.client import Client, RemoteInputError, Spans, device_document

pytestmark = pytest.mark.service


def test_public_package_exports_what_it_lists() -> None:
    assert "compute_spans" in cablespan.__all__ and "Client" in cablespan.__all__
    for name in cablespan.__all__:
        assert getattr(cablespan, name) is not None, name
    with pytest.raises(AttributeError):
        _ = cablespan.utils  # type: ignore[attr-defined]
    spans = cablespan.compute_spans(cablespan.cogiro(), cablespan.default_workspace())
    assert isinstance(spans, cablespan.SpanSet) and len(spans.polyhedra) == 8
    device = cablespan.stabilizer()
    result = cablespan.verify(spans, device.sweep)
    assert result.counts() == {"clear": 18, "contact": 6, "undecided": 0, "uncertified": 0}


def test_py_typed_ships_with_the_package() -> None:
    from importlib import resources

    assert resources.files("cablespan").joinpath("py.typed").is_file()


def test_health_and_spans_match_the_library(live_server) -> None:
    with Client(live_server) as api:
        health = api.health()
        assert health.status == "ok" and health.version == cablespan.__version__
        remote = api.compute_spans(method="sampled", samples=3)
    assert isinstance(remote, Spans)
    assert (remote.robot, remote.certified, remote.poses, len(remote.spans)) == (
        "CoGiRo",
        False,
        729,
        8,
    )
    local = cablespan.compute_spans(
        cablespan.cogiro(), cablespan.default_workspace(), method="sampled", samples=3
    ).to_dict()
    assert remote.spans == local["spans"]


def test_verify_through_the_client_gives_the_library_verdicts(live_server) -> None:
    doc = device_document()  # the stabilizer, meshes inlined as base64
    assert all("data_base64" in link["mesh"] for link in doc["links"])
    with Client(live_server) as api:
        report = api.verify(devices=[doc], mode="exact")
    entry = cablespan.stabilizer()
    robot, workspace = cablespan.cogiro(), cablespan.default_workspace()
    local = verification_report(
        VerifyInput(SpansInput(robot, workspace), (entry,), VerifyOptions(), mode="exact")
    )
    keys = ("cable", "link", "verdict", "nodes")
    strip = [{k: r.raw[k] for k in keys} for r in report.results]
    assert strip == [{k: r[k] for k in keys} for r in local["results"]]
    assert report.mode == "exact" and report.raw["results"] == [r.raw for r in report.results]
    assert report.verdicts == {"collision": 1, "clear": 23, "undecided": 0}
    (hit,) = report.having("collision")
    assert (hit.cable, hit.link, hit.lower_m, hit.upper_m) == ("8", "arm_z", 0.0, 0.0)
    assert report.min_clearance_m == local["summary"]["min_clearance_m"] == 0.0


def test_inline_html_report_over_http(live_server) -> None:
    with Client(live_server) as api:
        page = api.verify_html(devices=[device_document()], mode="exact")
    m = re.search(r'<script type="application/json" id="scene-data">(.*?)</script>', page, re.S)
    assert m is not None
    scene = json.loads(m.group(1).replace("<\\/", "</"))
    assert sum(i["kind"] == "span" for i in scene["items"]) == 8
    witnesses = [i for i in scene["items"] if i["kind"] == "witness"]
    assert [(i["cable"], i["link"]) for i in witnesses if i["visible"]] == [("8", "arm_z")]
    # The same request negotiated by Accept, and JSON stays the default.
    body = {"devices": [device_document()], "mode": "exact"}
    r = httpx.post(
        f"{live_server}/v1/verify", json=body, headers={"Accept": "text/html"}, timeout=180
    )
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert 'id="scene-data"' in r.text
    r = httpx.post(f"{live_server}/v1/verify?format=json", json=body, timeout=60)
    assert r.headers["content-type"].startswith("application/json")
    r = httpx.post(f"{live_server}/v1/verify?format=pdf", json=body)
    assert r.status_code == 422 and "format" in json.dumps(r.json())


def test_a_422_names_the_field(live_server) -> None:
    bad = {
        "position": {"min": [-0.5, -0.4, 3.5], "max": [0.5, 0.4, 3.0]},
        "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]},
    }
    with Client(live_server) as api, pytest.raises(RemoteInputError) as info:
        api.compute_spans(workspace=bad)
    assert info.value.field == "workspace.position.min[2]"
    assert "above" in info.value.message and info.value.status == 422
    assert isinstance(info.value, cablespan.InputError)


def test_cli_remote_mode_prints_what_local_mode_prints(live_server, capsys, tmp_path) -> None:
    from cablespan.service.cli import main

    assert main(["spans", "--json", "--method", "sampled", "--samples", "3"]) == 0
    local = json.loads(capsys.readouterr().out)
    argv = ["spans", "--json", "--method", "sampled", "--samples", "3", "--server", live_server]
    assert main(argv) == 0
    remote = json.loads(capsys.readouterr().out)
    assert remote["spans"] == local["spans"]
    page = tmp_path / "report.html"
    argv = ["verify", "--mode", "exact", "--server", live_server, "--report", str(page)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "verdicts: 1 collision, 23 clear, 0 undecided" in out
    assert f"wrote the HTML report to {page}" in out
    assert 'id="scene-data"' in page.read_text(encoding="utf-8")
    # Bad input refused by the server: exit 2 naming the option; no server: exit 3.
    assert main(["spans", "--samples", "99", "--method", "sampled", "--server", live_server]) == 2
    assert "--samples" in capsys.readouterr().err
    assert main(["spans", "--server", "http://127.0.0.1:9"]) == 3
    assert "ConnectError" in capsys.readouterr().err


def test_the_remote_gate_gives_the_local_exit_code_and_files(live_server, capsys, tmp_path):
    """The CI gate holds through the service: on the stabilizer, exact mode's collision
    fails ``--fail-on collision`` (exit 1) remotely as locally, with the same results and
    the same files (--scene, --report, --figure); an unreachable service is exit 3, a
    failed gate never; a verdict the mode cannot give is refused (exit 2)."""
    from cablespan.service.cli import main

    outcomes = {}
    for where, extra in (("local", []), ("remote", ["--server", live_server])):
        folder = tmp_path / where
        folder.mkdir()
        argv = [
            "verify", "--mode", "exact", "--json", "--fail-on", "collision", *extra,
            "--scene", str(folder / "scene.glb"), "--report", str(folder / "report.html"),
            "--figure", str(folder / "clearance.png"),
        ]  # fmt: skip
        code = main(argv)
        out, err = capsys.readouterr()
        outcomes[where] = (code, json.loads(out), sorted(p.name for p in folder.iterdir()))
        assert "wrote the scene" in err and "wrote the HTML report" in err
    (code, local, files), (rcode, remote, rfiles) = outcomes["local"], outcomes["remote"]
    assert code == rcode == 1
    assert files == rfiles == ["clearance.png", "report.html", "scene.glb"]
    verdicts = [(r["cable"], r["link"], r["verdict"]) for r in local["results"]]
    assert verdicts == [(r["cable"], r["link"], r["verdict"]) for r in remote["results"]]
    assert sum(v == "collision" for *_, v in verdicts) >= 1
    # The gate passes when the verdict does not occur (undecided: none on the stabilizer).
    assert (
        main(["verify", "--mode", "exact", "--fail-on", "undecided", "--server", live_server]) == 0
    )
    capsys.readouterr()
    # Unreachable: 3, and with --json one JSON error on stderr (stdout empty).
    argv = ["verify", "--mode", "exact", "--fail-on", "collision", "--json"]
    assert main([*argv, "--server", "http://127.0.0.1:9"]) == 3
    out, err = capsys.readouterr()
    error = json.loads(err)
    assert out == "" and error["exit_code"] == 3 and error["error"] == "service-unreachable"
    # Span mode gives no collision verdict: the gate could never fail, so it is refused.
    assert main(["verify", "--fail-on", "collision", "--server", live_server]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cablespan: error: --fail-on: = 'collision' is not a verdict of span")


def test_cli_remote_mode_takes_urdf_devices_and_the_designers_options(live_server, capsys):
    """A URDF device (uploaded with the meshes it names, placed by --mount) and
    --admissible give on the server what they give locally."""
    from cablespan.service.cli import main

    arm = str(Path(__file__).resolve().parents[1] / "examples" / "arm" / "arm.urdf")
    urdf = ["verify", "--json", "--device", arm, "--mount", "0", "0", "0.05", "0", "0", "90"]
    assert main(urdf) == 0
    local = json.loads(capsys.readouterr().out)
    assert main([*urdf, "--server", live_server]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert remote["summary"]["verdicts"] == local["summary"]["verdicts"]
    pairs = lambda report: [(r["cable"], r["link"], r["verdict"]) for r in report["results"]]  # noqa: E731
    assert pairs(remote) == pairs(local) and len(pairs(local)) == 8 * 5
    designer = ["verify", "--json", "--admissible", "--admissible-link", "arm_z"]
    designer += ["--resolution-deg", "90"]
    assert main(designer) == 0
    local = json.loads(capsys.readouterr().out)["admissible"]
    assert main([*designer, "--server", live_server]) == 0
    remote = json.loads(capsys.readouterr().out)["admissible"]
    assert remote == local and {row["link"] for row in local} == {"arm_z"}


def test_retry_after_on_429_is_honoured(tmp_path) -> None:
    """A tenant allowed one request at a time: while a long verification runs, a second
    request is answered 429 with Retry-After; the client waits that long and retries
    until it goes through, and gives up with an ApiError when it may not retry."""
    import threading

    from support.live_server import LiveServer

    from cablespan.client import ApiError

    env = {
        "CABLESPAN_AUTH": "off",
        "CABLESPAN_DATA_DIR": str(tmp_path),
        "CABLESPAN_PER_TENANT_CONCURRENCY": "1",
    }
    with LiveServer(env=env) as url:
        long_body = {
            "devices": [device_document()],
            "mode": "exact",
            "clearance": True,
            "tolerance_m": 1e-8,  # never closes: runs until its time limit
            "time_limit_s": 12.0,
        }
        done: dict = {}

        def long_run() -> None:
            # It only has to hold the tenant's slot: on a loaded machine its time limit
            # may run out while the spans are computed (a 422 naming the limit).
            with Client(url) as api:
                try:
                    done["report"] = api.verify(**long_body)
                except RemoteInputError as exc:
                    done["error"] = exc

        worker = threading.Thread(target=long_run)
        worker.start()
        try:
            deadline = time.monotonic() + 10.0
            first = None
            while time.monotonic() < deadline:
                r = httpx.post(f"{url}/v1/spans", json={"method": "sampled", "samples": 2})
                if r.status_code == 429:
                    first = r
                    break
                time.sleep(0.05)
            assert first is not None, "the long request never held the tenant's slot"
            assert int(first.headers["Retry-After"]) >= 1
            assert first.json()["type"].endswith("/too-many-requests")
            with Client(url, max_retries=0) as api, pytest.raises(ApiError) as info:
                api.compute_spans(method="sampled", samples=2)
            assert info.value.status == 429 and info.value.slug == "too-many-requests"
            waits: list[float] = []

            def sleep(seconds: float) -> None:
                waits.append(seconds)
                time.sleep(seconds)

            with Client(url, max_retries=60, sleep=sleep) as api:
                spans = api.compute_spans(method="sampled", samples=2)
                assert api.retries >= 1 and api.retries == len(waits)
            assert spans.poses == 64 and len(spans.spans) == 8
            assert all(w == float(first.headers["Retry-After"]) for w in waits)
        finally:
            worker.join(timeout=120)
        if "error" in done:
            assert "time_limit_s = 12 s ran out" in str(done["error"])
            assert str(done["error"]).count("ran out") == 1
        else:
            assert done["report"].mode == "exact"
