"""``cablespan warmup``: compile every kernel once, at install or build time.

``make`` runs it when it sets up a clone, the image build runs it, and the wheel is built
after it, so the first real call of a fresh install does not compile. In a process of its
own (numba's JIT only) it runs the warm-up problem, so numba caches every kernel
(`cablespan.geometry.warmup`, `cablespan.geometry.kernel_cache`), then compiles the same
kernels ahead of time into one extension module that later processes load without
numba (`cablespan.geometry.compiled_build`; skipped when it is already up to date, and
only reported when it cannot be built, e.g. without a C compiler). It also writes the
bytecode of the `geometry` and `service` packages where their directories are writable:
a clone has none until a module is first imported, and compiling this project's modules
cost a clone's first call about 0.5 s (pip writes it for a wheel at install time).
Prints one line; exit code 1 when a kernel is still not compiled afterwards (a kernel
the warm-up problem does not reach).
"""

from __future__ import annotations

import argparse


def add_warmup_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "warmup",
        help="compile every numba kernel once (install and build time)",
        description="Run every compiled kernel once on a tiny problem, so that later "
        "processes load them from numba's cache instead of compiling them.",
    )
    parser.add_argument(
        "--prune",
        action="store_true",
        help="first delete stale kernel cache files shipped in the package directory",
    )
    parser.set_defaults(run=run_warmup)


def run_warmup(args: argparse.Namespace) -> int:
    from cablespan.geometry import kernel_cache
    from cablespan.geometry.compiled_build import build_in_subprocess

    removed = kernel_cache.prune_stale() if args.prune else 0
    report = build_in_subprocess()
    compiled = _write_bytecode()
    where = report.get("cache_dirs") or []
    if report.get("built"):
        ahead = (
            f"ahead of time: {report['exports']} exports"
            + (f" built in {report['compile_s']:.1f} s" if "compile_s" in report else "")
            + f" ({report['module']})"
        )
    else:
        ahead = f"ahead of time: not built ({report.get('why', 'unknown')})"
    uncompiled = report.get("uncompiled", ["(the warm-up failed)"])
    print(
        f"warm-up: {report.get('kernels', 0)} kernels in {report.get('warm_up_s', 0.0):.2f} s"
        + (f", {removed} stale cache files removed" if removed else "")
        + f"; cache: {', '.join(where) or 'none (not cached)'}"
        + f"; {ahead}"
        + f"; bytecode: {'written' if compiled else 'not written (read-only)'}"
        + (f"; NOT COMPILED: {', '.join(uncompiled)}" if uncompiled else "")
    )
    return 1 if uncompiled else 0


def _write_bytecode() -> bool:
    """Compile the modules of `geometry` and `service` to bytecode next to them (what
    Python would write on first import); False where a directory is not writable."""
    import compileall

    from cablespan import geometry, service

    ok = True
    for package in (geometry, service):
        for path in package.__path__:
            ok = bool(compileall.compile_dir(path, quiet=2)) and ok
    return ok
