"""Progress bars of the command line: rich's, on stderr, only when stderr is a terminal.

The console script runs in a subprocess whose stderr (and, for colours, stdout) is a
pseudo-terminal (`os.openpty`): the bars of each long step are drawn there; with
stderr a pipe, or with ``--quiet``, nothing is written to stderr at all, and ``--json``
prints the same JSON whatever the terminal.
"""

from __future__ import annotations

import json
import sys

import pytest
from cablespan.service.cli.console import Steps
from support.terminal import run_cli

BAR = "━"  # rich's bar character
ESC = "\x1b"


@pytest.mark.slow
def test_exact_mode_draws_a_bar_per_stage_on_a_terminal_and_nothing_elsewhere():
    args = ["verify", "--mode", "exact", "--exact-max-nodes", "50"]
    code, out, err = run_cli(args, stderr_tty=True)
    assert code == 0
    # The spans' step, then the pairs of exact mode, as rich draws them on a terminal.
    assert "spans" in err and "exact mode pairs" in err and BAR in err
    assert "✓" in err  # finished steps keep their line, ticked
    assert ESC in err  # a live display (cursor moves, colours)
    # The results are on stdout, untouched by the bars: a pipe gets plain text.
    assert "verdicts: 1 collision, 23 clear, 0 undecided" in out and ESC not in out
    # stderr a pipe: no bar, not even an empty line; the same stdout.
    code, piped, err = run_cli(args, stderr_tty=False)
    assert (code, err) == (0, "")
    strip = lambda text: [ln for ln in text.splitlines() if " ms" not in ln]  # noqa: E731
    assert strip(piped) == strip(out)
    # --quiet on a terminal: nothing on stderr either.
    code, quiet, err = run_cli([*args, "--quiet"], stderr_tty=True)
    assert (code, err) == (0, "")
    assert strip(quiet) == strip(out)


@pytest.mark.slow
def test_span_mode_spans_and_outputs_have_bars_and_json_is_unchanged(tmp_path):
    figure = tmp_path / "clearance.png"
    args = ["verify", "--json", "--figure", str(figure)]
    code, out, err = run_cli(args, stderr_tty=True)
    assert code == 0 and figure.stat().st_size > 1000
    for step in ("spans", "span mode pairs", "clearance chart"):
        assert step in err, step
    # --json: one line of json.dumps on stdout, whether stderr is a terminal or not.
    report = json.loads(out)
    assert out == json.dumps(report) + "\n"
    code, piped, piped_err = run_cli(args, stderr_tty=False)
    assert code == 0 and out.count("\n") == piped.count("\n") == 1
    without_timing = lambda r: {k: v for k, v in r.items() if k != "timing"}  # noqa: E731
    assert without_timing(json.loads(piped)) == without_timing(report)
    # The note naming the file is on stderr with --json; --quiet silences it (and the bars).
    assert piped_err == f"wrote the clearance chart (PNG) to {figure}\n"
    code, quiet, quiet_err = run_cli([*args, "--quiet"], stderr_tty=True)
    assert (code, quiet_err) == (0, "") and json.loads(quiet)["results"] == report["results"]
    # cablespan spans: its step on a terminal, none with --quiet.
    code, _, err = run_cli(["spans", "--method", "sampled", "--samples", "3"], stderr_tty=True)
    assert code == 0 and "spans" in err and "✓" in err
    code, _, err = run_cli(
        ["spans", "--method", "sampled", "--samples", "3", "-q"], stderr_tty=True
    )
    assert (code, err) == (0, "")


@pytest.mark.slow
def test_errors_stay_on_stderr_with_quiet_and_tables_are_coloured_on_a_terminal():
    code, out, err = run_cli(["verify", "--quiet", "--margin", "-1"], stderr_tty=False)
    assert code == 2 and out == ""
    assert err.startswith("cablespan: error: --margin")
    # stdout a terminal: the verdicts coloured (escape codes); a pipe: none (above).
    code, out, _ = run_cli(["verify", "--mode", "exact", "-q"], stderr_tty=False, stdout_tty=True)
    assert code == 0 and ESC in out and "collision" in out


def test_steps_count_the_core_s_reports_and_do_nothing_when_disabled(monkeypatch):
    """`Steps.core` maps the use cases' progress dicts to bars; disabled, it keeps none."""
    import io

    off = Steps(False)
    with off:
        off.core({"stage": "exact", "pairs_done": 0, "pairs_total": 3})
    assert off._progress is None and off._tasks == {}
    buffer = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buffer)
    on = Steps(True)
    with on:
        on.update("spans")
        on.core({"stage": "spans", "elapsed_s": 0.1})
        for k in range(3):
            report = {"stage": "exact", "pairs_done": k, "pairs_total": 3, "cable": "8"}
            on.core(report | {"link": "arm_z", "nodes": 5, "lower_m": 0.0, "upper_m": 0.002})
        on.core({"stage": "paving", "pairs_done": 2, "pairs_total": 4, "item": "cable 8 × z"})
        tasks = {t.description: t for t in on._progress.tasks}
        assert tasks["exact mode pairs"].completed == 2 and tasks["exact mode pairs"].total == 3
        assert tasks["spans"].finished and not tasks["exact mode pairs"].finished
        assert tasks["paving cable 8 × z"].completed == 2
    # Leaving the block without an error ends every step.
    assert all(t.finished for t in on._progress.tasks)
    assert "exact mode pairs" in buffer.getvalue()


@pytest.mark.slow
def test_a_remote_verification_has_its_bar_on_a_terminal_and_none_with_quiet(live_server):
    """``--server``: a step while the service verifies (and the client follows its job)."""
    args = ["verify", "--mode", "exact", "--server", live_server]
    code, out, err = run_cli(args, stderr_tty=True)
    assert code == 0 and "verdicts: 1 collision, 23 clear, 0 undecided" in out
    assert "verification on the server" in err and "✓" in err
    code, quiet, err = run_cli([*args, "--quiet"], stderr_tty=True)
    assert (code, err) == (0, "")
    assert "verdicts: 1 collision, 23 clear, 0 undecided" in quiet


def test_the_core_s_progress_hooks_count_work_and_change_no_result():
    """`pave` and `admissible_ranges` report their work to a plain callback; with it
    or without, the same boxes and ranges."""
    import numpy as np
    import trimesh
    from cablespan.geometry.design.admissible import admissible_ranges
    from cablespan.geometry.design.paving import pave
    from cablespan.geometry.exact.search import ExactOptions
    from cablespan.geometry.model.device import Device, Joint, make_link
    from cablespan.geometry.model.euler import EulerConvention
    from cablespan.geometry.model.robot import Robot
    from cablespan.geometry.model.sweep import JointSweep
    from cablespan.geometry.model.workspace import Workspace
    from cablespan.geometry.spans.span_set import compute_spans

    # One cable from the platform's origin to (5, 0, 10); a 0.2 m cube on an arm that
    # turns about z around (2.5, 0, 5), the middle of the cable.
    robot = Robot(
        name="one",
        euler=EulerConvention("XYZ"),
        names=("c",),
        base_anchors=np.array([[5.0, 0.0, 10.0]]),
        platform_anchors=np.zeros((1, 3)),
        radii=np.array([0.0]),
    )
    yaw = np.deg2rad(10.0)
    lo, hi = np.array([-0.5, 0.0, 0.0]), np.array([0.5, 0.0, 0.0])
    ws = Workspace(lo, hi, np.array([0.0, 0.0, -yaw]), np.array([0.0, 0.0, yaw]))
    cube = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    cube.apply_translation([0.4, 0.0, 0.0])
    tf = np.eye(4)
    tf[:3, 3] = [2.5, 0.0, 5.0]
    joint = Joint("turn", "revolute", None, "cube", tf, np.eye(3)[2], -np.pi, np.pi)
    device = Device("d", (make_link("cube", cube.vertices, cube.faces),), (joint,))
    sweep = JointSweep(device)
    options = ExactOptions(max_nodes=200)
    calls: list[tuple[int, int]] = []
    quiet = pave(robot, ws, sweep, "c", "cube", 0.5, np.deg2rad(10.0), options)
    counted = pave(
        robot,
        ws,
        sweep,
        "c",
        "cube",
        0.5,
        np.deg2rad(10.0),
        options,
        progress=lambda *c: calls.append(c),
    )
    assert [(b.status, b.lo.tolist(), b.hi.tolist()) for b in counted.boxes] == [
        (b.status, b.lo.tolist(), b.hi.tolist()) for b in quiet.boxes
    ]
    decided = [done for done, _ in calls]
    assert decided == list(range(1, len(calls) + 1))  # one call per decision
    assert calls[-1][0] == calls[-1][1] >= len(counted.boxes)  # nothing left queued
    spans = compute_spans(robot, ws)
    items: list[tuple[int, int]] = []
    args = (spans, sweep, np.deg2rad(30.0), 0.001, options)
    plain = admissible_ranges(*args)
    hooked = admissible_ranges(*args, progress=lambda *c: items.append(c))
    ranges = lambda result: [  # noqa: E731
        (a.link, a.joint, r.lower, r.upper, r.status, r.cables) for a in result for r in a.ranges
    ]
    assert ranges(hooked) == ranges(plain) and len(ranges(plain)) >= 1
    assert items == [(0, 1), (1, 1)]  # one (link, joint): started, then done
