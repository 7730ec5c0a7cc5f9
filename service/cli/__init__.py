"""The ``cablespan`` command line: `main` (the console script).

Each subcommand is a module of this package with one ``add_<name>_command(subparsers)``
function that declares its arguments and sets ``run`` to a function of the parsed
arguments returning the exit code; `SUBCOMMANDS` lists them. Arguments shared by
subcommands are in `cablespan.service.cli.arguments`.

Every bad input ends the process with exit code 2 and one line on stderr,
``cablespan: error: <field>: <what is wrong>`` (with ``--json``, one JSON object), never
a traceback; the exit codes are `cablespan.service.problems`' ``EXIT_*``.

The console script is `run`: `main`, then `exit_now`, which ends the process without
the interpreter's teardown (see its docstring: about 0.1–0.3 s of CPU once numba's
kernels are loaded). Tests call `main`, which returns.
"""

from __future__ import annotations

import argparse
import atexit
import json
import logging
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import NoReturn

from cablespan.geometry.errors import CablespanError, InputError
from cablespan.service import __version__
from cablespan.service.cli.interference import add_interference_command
from cablespan.service.cli.keys import add_keys_command
from cablespan.service.cli.spans import add_spans_command
from cablespan.service.cli.study import add_study_command
from cablespan.service.cli.trajectory import add_trajectory_command
from cablespan.service.cli.verify import add_verify_command
from cablespan.service.cli.warmup import add_warmup_command
from cablespan.service.problems import EXIT_FAILED, EXIT_INPUT, error_slug, exit_code

PROG = "cablespan"
# Fields named by the geometry core that are command-line options here.
CORE_FIELD_NAMES = {"tolerance": "--tolerance", "samples": "--samples", "method": "--method"}


class UsageError(Exception):
    """A malformed command line (argparse's complaints, raised instead of exiting)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    add_spans_command,
    add_verify_command,
    add_interference_command,
    add_trajectory_command,
    add_keys_command,
    add_warmup_command,
    add_study_command,
)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Certified cable-span polyhedra of cable-driven parallel robots.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add_command in SUBCOMMANDS:
        add_command(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line and return its exit code: 0 done, 1 a ``--fail-on``
    verdict occurred, 2 bad input, 3 the verification could not be done (a budget, the
    service failed or could not be reached; `cablespan.service.problems.EXIT_FAILED`).
    With ``--json`` an error is one JSON object on stderr, else one line."""
    argv = sys.argv[1:] if argv is None else list(argv)
    as_json = "--json" in argv
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except UsageError as exc:
        return _fail(str(exc), EXIT_INPUT, as_json)
    except InputError as exc:
        field = CORE_FIELD_NAMES.get(exc.field, exc.field)
        message = f"{field}: {exc.message}" if field else exc.message
        return _fail(message, exit_code(exc), as_json, field or None, "invalid-input")
    except CablespanError as exc:
        return _fail(str(exc), exit_code(exc), as_json, None, _slug(exc))
    except BrokenPipeError:  # e.g. `cablespan spans --json | head -c 100`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return EXIT_FAILED


def run() -> NoReturn:
    """The ``cablespan`` console script (and ``python -m cablespan.service.cli``): `main`
    on ``sys.argv``, then `exit_now` with its exit code."""
    exit_now(main())


def exit_now(code: int) -> NoReturn:
    """End the process with exit code ``code`` as the interpreter would, minus its
    teardown.

    Python's own exit waits for the non-daemon threads, runs the `atexit` handlers
    (here: the service's leftover-worker reaper, multiprocessing's, logging's, numba's
    and llvmlite's), flushes stdout and stderr, then frees every module and object one
    by one. That last part does nothing a user sees (every file this command line
    writes is closed when written) and costs 0.1 s of CPU after the imports alone, 0.2–0.3 s
    once numba has loaded compiled kernels (LLVM's code and memory managers are torn
    down). So this does the rest in that order and ends with `os._exit`. A process that
    still runs a non-daemon thread exits the ordinary way."""
    others = [t for t in threading.enumerate() if t is not threading.current_thread()]
    if any(t.is_alive() and not t.daemon for t in others):
        sys.exit(code)
    atexit._run_exitfuncs()
    logging.shutdown()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:  # the reader left: what Python's own exit would report
        code = code or EXIT_FAILED
    os._exit(code)


def _slug(exc: CablespanError) -> str:
    """What went wrong, as the service's problem types name it; a remote error keeps
    the service's own."""
    from cablespan.client import ServiceUnreachable

    if isinstance(exc, ServiceUnreachable):
        return "service-unreachable"
    return str(getattr(exc, "slug", "") or error_slug(exc))


def _fail(
    message: str,
    code: int,
    as_json: bool = False,
    field: str | None = None,
    kind: str = "usage",
) -> int:
    text = " ".join(message.split())
    if as_json:  # stdout stays the results' JSON (none here); the error is on stderr
        error = {"error": kind, "field": field, "message": text, "exit_code": code}
        print(json.dumps(error), file=sys.stderr)
    else:
        print(f"{PROG}: error: {text}", file=sys.stderr)
    return code


if __name__ == "__main__":
    run()
