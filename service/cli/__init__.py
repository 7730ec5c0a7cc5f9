"""The ``cablespan`` command line: `run` (the console script) and `main` (what it runs).

Each subcommand is a module of this package with one ``add_<name>_command(subparsers)``
function that declares its arguments and sets ``run`` to a function of the parsed
arguments returning the exit code; `SUBCOMMANDS` lists them. Arguments shared by
subcommands are in `cablespan.service.cli.arguments`.

Every bad input ends the process with exit code 2 and one line on stderr,
``cablespan: error: <field>: <what is wrong>`` (with ``--json``, one JSON object), never
a traceback; the exit codes are `cablespan.service.problems`' ``EXIT_*``.

The console script is `run`: `main` with the cyclic garbage collector paused while the
command's modules import (`start_up`), then `exit_now`, which ends the process without
the interpreter's teardown. This package's own imports are light (the subcommands load
in `build_parser`) so that the pause covers them. Tests call `main`, which returns.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import importlib
import json
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import NoReturn

PROG = "cablespan"
# Fields named by the geometry core that are command-line options here.
CORE_FIELD_NAMES = {"tolerance": "--tolerance", "samples": "--samples", "method": "--method"}


class UsageError(Exception):
    """A malformed command line (argparse's complaints, raised instead of exiting)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


# Each subcommand: the module of this package and its ``add_<name>_command``.
SUBCOMMANDS: tuple[str, ...] = (
    "spans",
    "verify",
    "interference",
    "trajectory",
    "keys",
    "warmup",
    "study",
)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The command line's parser, every subcommand declared; given the command line
    ``argv`` whose first word is a subcommand, that one alone (only its module is
    imported: parsing ``argv`` gives the same result and the same errors, as argparse
    reads nothing of the other subcommands then). Help before the command, or an
    unknown command, declares them all."""
    from cablespan.service import __version__

    parser = _Parser(
        prog=PROG,
        description="Certified cable-span polyhedra of cable-driven parallel robots.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    named = [argv[0]] if argv and argv[0] in SUBCOMMANDS else SUBCOMMANDS
    for name in named:
        module = importlib.import_module(f"{__name__}.{name}")
        getattr(module, f"add_{name}_command")(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line and return its exit code: 0 done, 1 a ``--fail-on``
    verdict occurred, 2 bad input, 3 the verification could not be done (a budget, the
    service failed or could not be reached; `cablespan.service.problems.EXIT_FAILED`).
    With ``--json`` an error is one JSON object on stderr, else one line."""
    return _main(argv, lambda args: None)


def _main(argv: Sequence[str] | None, parsed: Callable[[argparse.Namespace], None]) -> int:
    """`main`, calling ``parsed(args)`` once the command line is parsed (its modules
    loaded) and before the command runs."""
    from cablespan.geometry.errors import CablespanError, InputError
    from cablespan.service.problems import EXIT_FAILED, EXIT_INPUT, exit_code

    argv = sys.argv[1:] if argv is None else list(argv)
    as_json = "--json" in argv
    try:
        args = build_parser(argv).parse_args(argv)
        parsed(args)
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


# What OpenBLAS (numpy's and scipy's own copy) reads its thread count from, in order.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def run() -> NoReturn:
    """The ``cablespan`` console script (and ``python -m cablespan.service.cli``): `main`
    on ``sys.argv`` within `start_up`, then `exit_now` with its exit code.

    The command's BLAS runs on one thread unless one of `BLAS_THREAD_VARIABLES` says
    otherwise: numpy and scipy each load an OpenBLAS that starts a pool of threads (one
    per core) when imported, about 0.04 s of CPU each on two cores, for products of
    3 × 3 to n × 3 matrices that OpenBLAS computes on one thread anyway (the same
    bytes out; docs/performance.md). Worker processes inherit it (Dask's own workers
    are set to one thread as well)."""
    gc.disable()
    if not any(os.environ.get(name) for name in BLAS_THREAD_VARIABLES):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
    exit_now(_main(None, start_up))


def start_up(args: argparse.Namespace | None = None) -> None:
    """End the command line's start-up: the collector, paused by `run` while the
    command's modules imported, resumes with every object made so far frozen. A local
    command that sets ``starts_numba`` (``cablespan verify``) runs numba's one-time
    start-up first, within the pause (`cablespan.geometry.warmup.start_numba`: about
    35 ms less CPU); ``cablespan spans`` does not, as it reports that start-up apart.

    Importing numpy, numba, scipy, pydantic and this package makes about 130,000 objects
    that the collector tracks and that live as long as the process; the collector would
    walk them again and again while they are made (each full collection visits every
    tracked object) and at every later full collection. `gc.freeze` moves them to a
    permanent generation that collections skip: about 0.09 s less CPU per process for
    the stabilizer's exact clearance (docs/performance.md), the same results.
    Collections of the command's own objects go on as before."""
    if args is not None and getattr(args, "starts_numba", False) and not args.server:
        from cablespan.geometry.warmup import start_numba

        start_numba()
    gc.freeze()
    gc.enable()


def exit_now(code: int) -> NoReturn:
    """End the process with exit code ``code`` as the interpreter would, minus its
    teardown.

    Python's own exit waits for the non-daemon threads, runs the `atexit` handlers
    (here: the service's leftover-worker reaper, multiprocessing's, logging's, numba's
    and llvmlite's), flushes stdout and stderr, then frees every module and object one
    by one. That last part does nothing a user sees (every file this command line
    writes is closed when written) and costs 0.1 s of CPU after the imports alone,
    0.2–0.3 s once numba has loaded compiled kernels. So this does the rest in that
    order and ends with `os._exit`. A process that still runs a non-daemon thread exits
    the ordinary way."""
    others = [t for t in threading.enumerate() if t is not threading.current_thread()]
    if any(t.is_alive() and not t.daemon for t in others):
        sys.exit(code)
    atexit._run_exitfuncs()  # logging's shutdown among them
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except BrokenPipeError:  # the reader left: what Python's own exit would report
        from cablespan.service.problems import EXIT_FAILED

        code = code or EXIT_FAILED
    os._exit(code)


def _slug(exc: Exception) -> str:
    """What went wrong, as the service's problem types name it; a remote error keeps
    the service's own."""
    from cablespan.service.problems import error_slug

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
