"""The console script's start-up and exit (`cablespan.service.cli.run`): the collector
paused while the command's modules import, then frozen; the process ended by
`exit_now` without the interpreter's teardown. None of it may change what a command
prints or returns: the installed ``cablespan`` gives the same JSON, bit for bit
without its seconds, and the same exit codes as `main` called in-process."""

from __future__ import annotations

import contextlib
import gc
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cablespan.service.cli import BLAS_THREAD_VARIABLES, SUBCOMMANDS, main, start_up
from support.json_results import without_seconds

CONSOLE_SCRIPT = Path(sys.executable).parent / "cablespan"


def in_process(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


def canonical(text: str) -> str:
    return json.dumps(without_seconds(json.loads(text)), sort_keys=True)


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv, expected_exit",
    [
        (["spans", "--json"], 0),
        (["verify", "--mode", "exact", "--fail-on", "collision", "--json"], 1),
        (["verify", "--mode", "exact", "--clearance", "--tolerance", "0.0001", "--json"], 0),
    ],
)
def test_console_script_gives_main_s_json_and_exit_code(argv, expected_exit):
    """The stabilizer's exact answers and CoGiRo's spans through the installed script
    (a pipe: stdout is flushed before the process ends) against `main` in-process."""
    done = subprocess.run([str(CONSOLE_SCRIPT), *argv], capture_output=True, text=True)
    code, text = in_process(argv)
    assert done.returncode == code == expected_exit, done.stderr
    assert done.stderr == ""
    assert canonical(done.stdout) == canonical(text)
    if argv[0] == "verify":  # a real answer, not two empty ones
        verdicts = json.loads(text)["summary"]["verdicts"]
        assert verdicts["collision"] == 1 and verdicts["clear"] == 23


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_exit_now_runs_atexit_flushes_and_keeps_the_exit_code():
    """What Python's own exit does that a user sees: the atexit handlers (the service's
    worker reaper is one), buffered output on both streams, the exit code."""
    done = _python(
        "import atexit, sys\n"
        "from cablespan.service.cli import exit_now\n"
        "atexit.register(lambda: print('handler ran'))\n"
        "print('x' * 100_000)\n"
        "print('on stderr', file=sys.stderr, end='')\n"
        "exit_now(3)\n"
    )
    assert done.returncode == 3
    assert done.stdout == "x" * 100_000 + "\nhandler ran\n"
    assert done.stderr == "on stderr"


def test_exit_now_waits_for_a_running_non_daemon_thread():
    done = _python(
        "import threading, time\n"
        "from cablespan.service.cli import exit_now\n"
        "threading.Thread(target=lambda: (time.sleep(0.3), print('thread done'))).start()\n"
        "exit_now(0)\n"
    )
    assert done.returncode == 0
    assert done.stdout == "thread done\n"


def test_start_up_resumes_the_collector_with_the_start_up_objects_frozen():
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        start_up()
        assert gc.isenabled()
        assert gc.get_freeze_count() > 10_000  # this process's modules, at least
    finally:
        gc.unfreeze()
        if not was_enabled:
            gc.disable()


def test_the_command_line_package_imports_no_subcommand_until_parsing():
    """`run` pauses the collector before the subcommands import: the package itself
    loads neither them nor numpy."""
    done = _python(
        "import sys\n"
        "import cablespan.service.cli\n"
        "heavy = [m for m in sys.modules if m.startswith('cablespan.service.cli.')\n"
        "         or m in ('numpy', 'numba', 'scipy', 'pydantic')]\n"
        "print(heavy)\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "[]\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["spans", "--samples", "3", "--method", "sampled", "--json"],
        ["verify", "--mode", "exact", "--clearance", "--tolerance", "0.0001"],
        ["verify", "--tolerance", "-1"],
        ["verify", "--no-such-option"],
        ["verify"],
        ["no-such-command"],
        ["--json", "spans"],
    ],
)
def test_a_parser_of_the_named_command_alone_parses_as_the_whole_one(argv):
    """`build_parser(argv)` declares only the subcommand ``argv`` starts with: the same
    namespace, or the same usage error, as the parser of every subcommand."""
    from cablespan.service.cli import UsageError, build_parser

    def parsed(parser):
        try:
            return vars(parser.parse_args(argv))
        except UsageError as exc:
            return f"usage error: {exc}"

    assert parsed(build_parser(argv)) == parsed(build_parser())
    choices = build_parser(argv)._subparsers._group_actions[0].choices
    assert list(choices) == ([argv[0]] if argv[0] in SUBCOMMANDS else list(SUBCOMMANDS))


def test_a_command_imports_no_other_command_s_module():
    done = _python(
        "import sys\n"
        "from cablespan.service.cli import main\n"
        "main(['spans', '--samples', '2', '--method', 'sampled', '--json'])\n"
        "print(sorted(m for m in sys.modules if m.startswith('cablespan.service.cli.')))\n"
    )
    assert done.returncode == 0, done.stderr
    loaded = done.stdout.splitlines()[-1]
    assert "cablespan.service.cli.spans" in loaded
    for other in set(SUBCOMMANDS) - {"spans"}:
        assert f"cablespan.service.cli.{other}'" not in loaded


def test_the_stabilizer_s_exact_clearance_imports_neither_scipy_spatial_nor_sparse():
    """The hulls (geometry/hull.py), the mesh components (geometry/components.py) and
    the URDF rotations (`rpy_matrix`) of a verification need neither: importing them
    would cost each command line 0.07–0.09 s of CPU (docs/performance.md). The rest of
    the executor stays out as well."""
    done = _python(
        "import sys, io, contextlib\n"
        "from cablespan.service.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['verify', '--mode', 'exact', '--clearance', '--tolerance', '1e-4', '--json'])\n"
        "print(sorted(m for m in sys.modules if m.startswith(('scipy.spatial', 'scipy.sparse',\n"
        "      'cablespan.service.executor')) and m != 'cablespan.service.executor_errors'))\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[]"


BLAS_REPORT = (
    "import atexit, os, sys\n"
    "atexit.register(lambda: print(os.environ.get('OPENBLAS_NUM_THREADS'),\n"
    "                              len(os.listdir('/proc/self/task')), file=sys.stderr))\n"
    "sys.argv = ['cablespan', 'spans', '--json']\n"
    "from cablespan.service.cli import run\n"
    "run()\n"
)


def test_the_console_script_runs_blas_on_one_thread_unless_told_otherwise():
    """`run` sets ``OPENBLAS_NUM_THREADS=1`` before numpy and scipy load their
    OpenBLAS: the process ends with its main thread alone; a thread count the user set
    (``OMP_NUM_THREADS`` here) is left as it is."""
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    done = subprocess.run(
        [sys.executable, "-c", BLAS_REPORT], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["robot"] == "CoGiRo"
    assert done.stderr.split() == ["1", "1"]
    told = subprocess.run(
        [sys.executable, "-c", BLAS_REPORT],
        env={**env, "OMP_NUM_THREADS": "2"},
        capture_output=True,
        text=True,
    )
    assert told.returncode == 0, told.stderr
    assert told.stderr.split()[0] == "None"
