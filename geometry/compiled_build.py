"""Build the ahead-of-time module of the kernels (`cablespan.geometry.compiled`).

``python -m cablespan.geometry.compiled_build`` (run by ``cablespan warmup``, in a process
of its own with ``CABLESPAN_KERNELS=jit``): runs the warm-up problem on numba's
dispatchers (`cablespan.geometry.warmup.warm_up`), so each kernel holds every argument
type a first call of the public paths gives it, then compiles each kernel for each of
those types with numba's ahead-of-time compiler (``numba.pycc``, which needs a C compiler)
into one extension module in ``geometry/__pycache__``, and writes the manifest that
`compiled` reads: the fingerprint of the sources, the module's name, and per kernel its
exports with their argument types. Prints one JSON line (what was built, or why not);
exit code 0 either way unless the warm-up itself left a kernel uncompiled (1).

The module is for the architecture's generic processor (``target_cpu`` left empty), so
it runs on any processor of the architecture; numba's cached kernels stay as they were
(the fallback). Nothing here changes a result: a manifest only says which export has
exactly the argument types numba's dispatcher would specialise on.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import sysconfig
import tempfile
import time
import warnings
from pathlib import Path

from cablespan.geometry import compiled


def build() -> dict:
    """Warm up, then compile and write the module and manifest; what was done."""
    from cablespan.geometry.warmup import cache_dirs, warm_up

    if os.environ.get(compiled.MODE_VARIABLE) != "jit":
        raise RuntimeError(f"run with {compiled.MODE_VARIABLE}=jit")
    start = time.perf_counter()
    result = warm_up()
    warmed_s = time.perf_counter() - start
    report: dict = {
        "kernels": result.kernels,
        "uncompiled": list(result.uncompiled),
        "warm_up_s": round(warmed_s, 2),
        "cache_dirs": sorted(cache_dirs()),
    }
    if result.uncompiled:
        return {**report, "built": False, "why": "kernels the warm-up does not reach"}
    target = compiled.AOT_DIR
    try:
        target.mkdir(exist_ok=True)
        tempfile.TemporaryFile(dir=target).close()
    except OSError as exc:
        return {**report, "built": False, "why": f"{target} is not writable: {exc}"}
    fingerprint = compiled.fingerprint()
    name = f"kernels_aot_{fingerprint[:16]}"
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    module_path = target / f"{name}{suffix}"
    manifest = _manifest(target)
    if manifest.get("fingerprint") == fingerprint and module_path.is_file():
        exports = sum(len(e) for e in manifest["exports"].values())
        return {**report, "built": True, "exports": exports, "module": str(module_path)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pycc's pending deprecation
        try:
            from numba.pycc import CC
        except ImportError as exc:
            return {**report, "built": False, "why": f"numba.pycc: {exc}"}
    cc = CC(name)
    # This processor's model (as numba's JIT uses it); the generic one of the architecture
    # where the processor cannot be told (`compiled.processor`), so the module runs anywhere.
    cc.target_cpu = "host" if compiled.processor() else ""
    exports: dict[str, list[dict]] = {}
    skipped = []
    count = 0
    for record in compiled.records().values():
        dispatcher = record.dispatcher
        for argtypes in dispatcher.signatures:
            specs = [compiled.describe(t) for t in argtypes]
            if any(s is None for s in specs):
                skipped.append(f"{record.name}{argtypes}")
                continue
            signature = dispatcher.overloads[argtypes].signature
            export = f"k{count}"
            count += 1
            cc.export(export, signature)(record.func)
            exports.setdefault(record.name, []).append({"name": export, "args": specs})
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as build_dir:
        cc.output_dir = build_dir
        try:
            cc.compile()
        except Exception as exc:  # a missing C compiler, a kernel pycc cannot take
            return {**report, "built": False, "why": f"{type(exc).__name__}: {exc}"[:4000]}
        built = Path(build_dir) / f"{name}{suffix}"
        for old in target.glob(f"kernels_aot_*{suffix}"):
            old.unlink(missing_ok=True)
        partial = target / f".{name}.{os.getpid()}.tmp"
        shutil.copyfile(built, partial)
        os.replace(partial, target / built.name)
    manifest = {
        "fingerprint": fingerprint,
        "module": name,
        "exports": exports,
    }
    partial = target / f".{compiled.MANIFEST}.{os.getpid()}.tmp"
    partial.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    os.replace(partial, target / compiled.MANIFEST)
    return {
        **report,
        "built": True,
        "exports": count,
        "skipped": skipped,
        "module": str(target / built.name),
        "compile_s": round(time.perf_counter() - start, 2),
    }


def _manifest(target: Path) -> dict:
    try:
        return json.loads((target / compiled.MANIFEST).read_text())
    except (OSError, ValueError):
        return {}


def build_in_subprocess() -> dict:
    """`build` in a new process with numba's JIT only (this process may already run the
    kernels ahead of time); its report, or ``{"why": ...}`` when it failed."""
    import subprocess

    env = {**os.environ, compiled.MODE_VARIABLE: "jit"}
    # not ``-m``: that puts the working directory first on the path, and a source tree
    # there (the image's build runs in one) has a top-level cablespan/ of its own
    code = "import sys; del sys.path[0]; from cablespan.geometry.compiled_build import main; "
    argv = [sys.executable, "-c", code + "sys.exit(main())"]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    try:
        return json.loads(done.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"built": False, "why": (done.stderr or done.stdout).strip()[-2000:]}


def main() -> int:
    if os.environ.get(compiled.MODE_VARIABLE) != "jit":  # re-run with numba's JIT only
        report = build_in_subprocess()
        print(json.dumps(report))
        return 1 if report.get("uncompiled", [True]) else 0
    report = build()
    print(json.dumps(report))
    return 1 if report["uncompiled"] else 0


if __name__ == "__main__":
    sys.exit(main())
