"""Remote = local: ``cablespan verify --server URL`` prints the same tables and writes
the same files as the local command, with the same exit code.

A real uvicorn (the `live_server` fixture, tests/support/live_server.py) verifies the
stabilizer in exact mode (its one collision: cable 8 × arm_z); the local and the remote
run write ``--scene``, ``--report``, ``--figure`` and ``--swept`` into two folders,
compared file by file: the same bytes, but for the timings the report states (how
long this run took is not a result).
"""

from __future__ import annotations

import json
import re

import pytest
from cablespan.service.cli import main
from cablespan.service.cli.verify import report_command
from cablespan.service.report.html import embedded_json

# A timing as the report's page shows it ("total 1.23 s", "verification 0.35 s") and as
# its JSON holds it.
TIMING_TEXT = re.compile(r"(total|verification) \d+\.\d+ s")
TIMING_JSON = re.compile(r'"timing": ?\{[^}]*\}')


def without_timings(page: str) -> str:
    return TIMING_JSON.sub('"timing": {}', TIMING_TEXT.sub(r"\1 ? s", page))


def run_both(live_server, capsys, tmp_path, argv: list[str]):
    """{"local"|"remote": (exit code, stdout, stderr, {file name: bytes})}."""
    outcomes = {}
    for where, extra in (("local", []), ("remote", ["--server", live_server])):
        folder = tmp_path / where
        outputs = [
            *("--scene", str(folder / "scene.glb"), "--report", str(folder / "report.html")),
            *("--figure", str(folder / "clearance.png"), "--swept", str(folder / "swept")),
        ]
        folder.mkdir()
        code = main([*argv, *outputs, *extra])
        out, err = capsys.readouterr()
        files = {
            str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*"))
            if p.is_file()
        }
        # The lines naming the files name this run's folder: the same but for it.
        outcomes[where] = (code, out.replace(str(folder), "DIR"), err.replace(str(folder), "DIR"))
        outcomes[where] += (files,)
    return outcomes


@pytest.mark.slow
def test_remote_exact_gate_prints_and_writes_what_local_does(live_server, capsys, tmp_path):
    argv = ["verify", "--mode", "exact", "--fail-on", "collision"]
    both = run_both(live_server, capsys, tmp_path, argv)
    (code, out, err, files), (rcode, rout, rerr, rfiles) = both["local"], both["remote"]
    assert code == rcode == 1  # the collision fails the gate, remotely as locally
    names = ["clearance.png", "report.html", "scene.glb"]
    names += [f"swept/swept_arm_{a}.stl" for a in "xyz"]
    assert sorted(files) == sorted(rfiles) == sorted(names)
    for name in names:
        if name == "report.html":
            page, rpage = files[name].decode(), rfiles[name].decode()
            assert without_timings(rpage) == without_timings(page)
            report = embedded_json(page, "report-data")
            assert report["results"] == embedded_json(rpage, "report-data")["results"]
        else:
            assert rfiles[name] == files[name], name
    # The same table and lines on stdout (the timings of the footer aside).
    drop = lambda text: re.sub(r"spans \d+ ms, verify \d+ ms", "", text)  # noqa: E731
    assert drop(rout) == drop(out)
    assert "verdicts: 1 collision, 23 clear, 0 undecided" in out
    assert "wrote 3 swept volumes (m, platform frame" in out
    assert rerr == err == "wrote the scene (m, platform frame) to DIR/scene.glb\n"


@pytest.mark.slow
def test_remote_json_and_swept_units_equal_local_ones(live_server, capsys, tmp_path):
    """With --json the report is the same JSON (timing aside) and the file notes go to
    stderr; --swept in millimetres is the same STL bytes remotely."""
    argv = ["verify", "--json", "--units", "mm", "--fail-on", "contact"]
    both = run_both(live_server, capsys, tmp_path, argv)
    (code, out, err, files), (rcode, rout, rerr, rfiles) = both["local"], both["remote"]
    assert code == rcode == 1  # span mode: the stabilizer's contacts fail the gate
    local, remote = json.loads(out), json.loads(rout)
    local.pop("timing"), remote.pop("timing")
    assert remote == local
    assert rfiles["swept/swept_arm_x.stl"] == files["swept/swept_arm_x.stl"]
    assert rerr == err and "wrote 3 swept volumes (mm, platform frame" in err
    # --quiet: the notes go, the JSON and the exit code stay.
    code = main([*argv, "--quiet", "--server", live_server])
    out, err = capsys.readouterr()
    assert code == 1 and err == "" and json.loads(out)["results"] == local["results"]


def test_unreachable_service_is_exit_3_not_a_failed_gate(capsys):
    argv = ["verify", "--mode", "exact", "--fail-on", "collision", "--quiet"]
    assert main([*argv, "--server", "http://127.0.0.1:9"]) == 3
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("cablespan: error: ")


def test_the_report_records_the_command_without_server_or_key():
    argv = ["verify", "--server", "http://h:1", "--mode", "exact", "--api-key", "sk-1"]
    assert report_command(argv) == "cablespan verify --mode exact"
    assert report_command(["verify", "--server=http://h:1", "--api-key=k"]) == "cablespan verify"
    assert report_command([]) is None
