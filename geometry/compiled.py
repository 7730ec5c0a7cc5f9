"""The compiled kernels of `geometry`: `kernel`, the one decorator every kernel wears.

A kernel is a function of plain numpy code, compiled by numba. It runs in one of two
ways, the same machine code either way (docs/performance.md, "the kernels compiled
ahead of time"):

* **ahead of time** (the default when it is there): ``cablespan warmup`` compiles every
  kernel, for every argument type the warm-up problem calls it with, into one extension
  module, ``__pycache__/kernels_aot_<fingerprint>`` next to this file, with a manifest
  (`MANIFEST`) naming each export and its argument types. A process that finds a manifest
  matching this source tree loads that module (a few milliseconds, the fingerprint
included) and never imports numba: the
  command line then skips numba's import, its start-up (its typing and lowering
  registries, which import scipy.linalg) and the loading of each cached kernel, about
  0.3 s of CPU per process.
* **just in time**: ``numba.njit(cache=True)`` with the cache of
  `cablespan.geometry.kernel_cache`, when no fresh manifest is there (an edited source, a
  tree never warmed up) or when ``CABLESPAN_KERNELS=jit`` (`MODE_VARIABLE`) says so.

Ahead of time, a kernel is a small Python function that calls the export whose argument
types are *exactly* numba's own types of the arguments (`numba.typeof`: an array's dtype,
dimensions, layout ``C``/``F``/``A`` and read-only flag; float, int and bool scalars;
tuples of them). numba's dispatcher would run the same specialisation for those
arguments, so the two ways compute the same bits (tests/test_compiled.py compares them,
kernel by kernel and on whole verifications). Arguments of any other type go to numba's
dispatcher: the first such call imports numba, makes a dispatcher of every kernel and
puts them in place of the ahead-of-time functions in every module of the package that
holds one, so that numba can compile a kernel that calls another. The export's own
argument conversion checks little (only an array's item size), so this exact check is
what keeps a call from reading an array with the wrong layout.

Like numba's cached kernels, the module is built for the processor it is built on (its
model and flags are in the fingerprint, so another processor runs numba's kernels), and
without fast-math, so it rounds as the just-in-time kernel does; it does not depend on
the machine's load.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import platform
import sys
import sysconfig
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

PACKAGE_DIR = Path(__file__).resolve().parent
# Where ``cablespan warmup`` writes the module and its manifest (shipped in the wheel).
AOT_DIR = PACKAGE_DIR / "__pycache__"
MANIFEST = "kernels_aot.json"
# ``jit`` makes every kernel numba's dispatcher (the build itself, and the tests that
# compare the two ways); anything else, or unset, uses the module when it is fresh.
MODE_VARIABLE = "CABLESPAN_KERNELS"
# Bumped when the manifest's layout or the build changes meaning.
BUILD_FORMAT = 1

_INT64 = (-(2**63), 2**63)


class _Record:
    """One kernel: its Python source function, options, and what it is bound to."""

    __slots__ = ("dispatcher", "func", "name", "options", "wrapper")

    def __init__(self, func: Callable, options: dict[str, Any]) -> None:
        self.func = func
        self.options = options
        self.name = f"{func.__module__}.{func.__qualname__}"
        self.wrapper: Callable | None = None
        self.dispatcher: Any = None


_RECORDS: dict[str, _Record] = {}
_STATE: dict[str, Any] = {}  # "aot": the loaded module and manifest, or None; "jit": True
_SWITCH = threading.Lock()


def source_files() -> list[Path]:
    """Every Python file of the `geometry` package, in a fixed order: the fingerprint
    covers them all, since a kernel compiles in the constants of the modules it reads."""
    return sorted(
        (p for p in PACKAGE_DIR.rglob("*.py") if "__pycache__" not in p.parts),
        key=lambda p: p.relative_to(PACKAGE_DIR).as_posix(),
    )


def processor() -> str:
    """This processor's model and instruction-set extensions as the kernel reads them
    (``/proc/cpuinfo``: its first processor's model name and flags), or ``""`` where
    there is no such file. The module is built for the processor it is built on, as
    numba's cached kernels are, and used only on a processor with the same identity."""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return ""
    fields = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return f"{platform.machine()}|{fields.get('model name', '')}|{fields.get('flags', '')}"


def fingerprint() -> str:
    """What an ahead-of-time module must have been built from to be used here: the build
    format, the interpreter's extension suffix, numpy's version, the processor
    (`processor`) and every source file of the package, byte for byte."""
    digest = hashlib.sha256()
    parts = (str(BUILD_FORMAT), sysconfig.get_config_var("EXT_SUFFIX") or "", np.__version__)
    for part in (*parts, processor()):
        digest.update(part.encode() + b"\0")
    for path in source_files():
        digest.update(path.relative_to(PACKAGE_DIR).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


def mode() -> str:
    """``"aot"`` when the kernels run from the ahead-of-time module, else ``"jit"``."""
    return "aot" if _aot() is not None and not _STATE.get("jit") else "jit"


def _aot() -> tuple[Any, dict] | None:
    """The ahead-of-time module and its manifest, loaded once; None when there is none,
    it is stale, or `MODE_VARIABLE` asks for numba's JIT."""
    if "aot" not in _STATE:
        _STATE["aot"] = None if os.environ.get(MODE_VARIABLE) == "jit" else _load()
    return _STATE["aot"]


def _load() -> tuple[Any, dict] | None:
    try:
        manifest = json.loads((AOT_DIR / MANIFEST).read_text())
        if manifest.get("fingerprint") != fingerprint():
            return None
        name = manifest["module"]
        path = AOT_DIR / f"{name}{sysconfig.get_config_var('EXT_SUFFIX')}"
        loader = importlib.machinery.ExtensionFileLoader(name, str(path))
        spec = importlib.util.spec_from_file_location(name, path, loader=loader)
        if spec is None:
            return None
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except (OSError, ValueError, KeyError, ImportError):
        return None
    return module, manifest


def kernel(func: Callable | None = None, **options: Any) -> Any:
    """Make `func` a kernel: ``@kernel`` or ``@kernel(nogil=True, inline="always")``
    (numba's options; ``cache=True`` always)."""
    if func is None:
        return lambda f: kernel(f, **options)
    record = _Record(func, options)
    _RECORDS[record.name] = record
    loaded = _aot()
    if loaded is None or _STATE.get("jit"):
        record.dispatcher = _jit_dispatcher(record)
        return record.dispatcher
    module, manifest = loaded
    record.wrapper = _wrapper(record, module, manifest["exports"].get(record.name, []))
    return record.wrapper


def _jit_dispatcher(record: _Record) -> Any:
    from cablespan.geometry import kernel_cache

    kernel_cache.install()  # before the first dispatcher: numba picks its cache there
    import numba

    return numba.njit(cache=True, **record.options)(record.func)


def switch_to_jit() -> None:
    """From now on, every kernel is numba's dispatcher: each module of the package that
    holds an ahead-of-time function gets the dispatcher in its place (so numba can compile
    a kernel that calls another), and the functions themselves call it for any argument
    types they have no export for."""
    if _STATE.get("jit"):  # switched already: no lock on every later fallback call
        return
    with _SWITCH:  # two threads falling back at once switch once
        if _STATE.get("jit"):
            return
        for record in _RECORDS.values():
            if record.dispatcher is None:
                record.dispatcher = _jit_dispatcher(record)
        by_wrapper = {id(r.wrapper): r for r in _RECORDS.values() if r.wrapper is not None}
        for name, module in list(sys.modules.items()):
            if not name.startswith("cablespan.") or module is None:
                continue
            for attr, value in list(vars(module).items()):
                record = by_wrapper.get(id(value))
                if record is not None and value is record.wrapper:
                    setattr(module, attr, record.dispatcher)
        _STATE["jit"] = True


def _fallback(record: _Record) -> Callable:
    def call(*args: Any, **kwargs: Any) -> Any:
        _STATE.setdefault("fallbacks", {}).setdefault(record.name, None)
        switch_to_jit()
        return record.dispatcher(*args, **kwargs)

    return call


# The names the generated checks (`_check`) refer to, besides each dtype they add.
CHECK_NAMES: dict[str, Any] = {
    "_ndarray": np.ndarray,
    "_np_float64": np.float64,
    "_np_int64": np.int64,
    "_np_bool": np.bool_,
}


# Argument types as the manifest writes them (`describe`), and the check of each.
def _check(spec: list, value: str, names: dict[str, Any]) -> str:
    kind = spec[0]
    if kind == "float64":
        return f"(type({value}) is float or type({value}) is _np_float64)"
    if kind == "int64":
        return (
            f"((type({value}) is int and {_INT64[0]} <= {value} < {_INT64[1]})"
            f" or type({value}) is _np_int64)"
        )
    if kind == "bool":
        return f"(type({value}) is bool or type({value}) is _np_bool)"
    if kind == "tuple":
        parts = [f"type({value}) is tuple", f"len({value}) == {len(spec[1])}"]
        parts += [_check(s, f"{value}[{i}]", names) for i, s in enumerate(spec[1])]
        return "(" + " and ".join(parts) + ")"
    if kind == "array":
        _, dtype, ndim, layout, readonly, aligned = spec
        dtype_name = f"_dtype_{dtype}"
        names[dtype_name] = np.dtype(dtype)
        flags = f"(_f := {value}.flags)"
        layout_check = {
            "C": f"{flags}.c_contiguous",
            "F": f"not {flags}.c_contiguous and _f.f_contiguous",
            "A": f"not {flags}.c_contiguous and not _f.f_contiguous",
        }[layout]
        write = "not _f.writeable" if readonly else "_f.writeable"
        # numba types every array as aligned, whatever its address (`numba.typeof`)
        align = "True" if aligned else "False"
        # The dtype by identity first (numpy's built-in dtypes are one object each),
        # then by value (an unpickled array's dtype may be a copy).
        return (
            f"(type({value}) is _ndarray and ({value}.dtype is {dtype_name}"
            f" or {value}.dtype == {dtype_name}) and {value}.ndim == {ndim}"
            f" and {layout_check} and {write} and {align})"
        )
    raise ValueError(f"unknown argument type {spec!r}")


def _wrapper(record: _Record, module: Any, exports: list[dict]) -> Callable:
    """The Python function that calls the export matching its arguments' exact types,
    else numba's dispatcher (`switch_to_jit`). A kernel without exports (one only other
    kernels call) gets the fallback itself, without a function compiled for it."""
    if not exports:
        return _named(_fallback(record), record)
    import inspect

    params = list(inspect.signature(record.func).parameters.values())
    names: dict[str, Any] = {**CHECK_NAMES, "_jit": _fallback(record)}
    args = [p.name for p in params]
    header = []
    for p in params:
        if p.default is inspect.Parameter.empty:
            header.append(p.name)
        else:
            names[f"_default_{p.name}"] = p.default
            header.append(f"{p.name}=_default_{p.name}")
    lines = [f"def {record.func.__name__}({', '.join(header)}):"]
    for i, export in enumerate(exports):
        if len(export["args"]) != len(args):
            continue
        names[f"_export_{i}"] = getattr(module, export["name"])
        checks = " and ".join(
            _check(s, a, names) for s, a in zip(export["args"], args, strict=True)
        )
        lines.append(f"    if {checks or 'True'}:")
        lines.append(f"        return _export_{i}({', '.join(args)})")
    lines.append(f"    return _jit({', '.join(args)})")
    namespace = dict(names)
    exec(compile("\n".join(lines) + "\n", f"<kernel {record.name}>", "exec"), namespace)
    return _named(namespace[record.func.__name__], record)


def _named(wrapper: Any, record: _Record) -> Callable:
    """`wrapper` with the kernel's name, documentation and source function."""
    wrapper.__module__ = record.func.__module__
    wrapper.__qualname__ = record.func.__qualname__
    wrapper.__doc__ = record.func.__doc__
    wrapper.__wrapped__ = record.func
    wrapper.py_func = record.func
    return wrapper


def describe(numba_type: Any) -> list | None:
    """The manifest's form of one numba argument type, or None when the ahead-of-time
    module cannot take it (the kernel then keeps numba's dispatcher for it)."""
    from numba import types

    # exactly these classes: a named tuple or a record array is typed apart by numba, and
    # a plain tuple or array must never reach an export compiled for one
    if type(numba_type) is types.Array:
        if numba_type.dtype not in (types.float64, types.int64, types.boolean):
            return None
        dtype = {types.float64: "float64", types.int64: "int64", types.boolean: "bool"}
        return [
            "array",
            dtype[numba_type.dtype],
            numba_type.ndim,
            numba_type.layout,
            not numba_type.mutable,
            bool(numba_type.aligned),
        ]
    if type(numba_type) in (types.Tuple, types.UniTuple):
        parts = [describe(t) for t in numba_type.types]
        return None if any(p is None for p in parts) else ["tuple", parts]
    if numba_type == types.float64:
        return ["float64"]
    if numba_type == types.int64:
        return ["int64"]
    if numba_type == types.boolean:
        return ["bool"]
    return None


def fallbacks() -> list[str]:
    """The kernels called, ahead of time, with argument types they have no export for
    (such calls ran numba's dispatcher), each once, in the order of their first such
    call."""
    return list(_STATE.get("fallbacks", []))


def records() -> dict[str, _Record]:
    """Every kernel defined so far, by ``module.qualname``."""
    return dict(_RECORDS)
