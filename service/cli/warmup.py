"""``cablespan warmup``: compile (or load) every numba kernel once, at install or build time.

``make`` runs it when it sets up a clone, the image build runs it, and the wheel is built
after it, so the first real call of a fresh install does not compile (see
`cablespan.geometry.warmup` and `cablespan.geometry.kernel_cache`). It also writes the bytecode of
the
`geometry` and `service` packages where their directories are writable: a clone has none
until a module is first imported, and compiling this project's modules cost a clone's
first call about 0.5 s (pip writes it for a wheel at install time). Prints one line;
exit code 1 when a kernel is still not compiled afterwards (a kernel the warm-up problem
does not reach).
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
    from cablespan.geometry.warmup import cache_dirs, warm_up

    removed = kernel_cache.prune_stale() if args.prune else 0
    result = warm_up()
    where = sorted(cache_dirs())
    compiled = _write_bytecode()
    print(
        f"warm-up: {result.kernels} kernels in {result.elapsed_s:.2f} s"
        + (f", {removed} stale cache files removed" if removed else "")
        + f"; cache: {', '.join(where) or 'none (not cached)'}"
        + f"; bytecode: {'written' if compiled else 'not written (read-only)'}"
        + (f"; NOT COMPILED: {', '.join(result.uncompiled)}" if result.uncompiled else "")
    )
    return 1 if result.uncompiled else 0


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
