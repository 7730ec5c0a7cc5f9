"""Where numba keeps the compiled kernels of `geometry`; installed by ``geometry/__init__``.

numba's ``cache=True`` picks a cache directory when a kernel is *defined*, at import,
and raises ``cannot cache function 'support_kernel': no locator available`` when it
finds no writable one: the case of a read-only site-packages and a user without a home
directory, as in a container. `KernelCacheLocator` goes first in numba's list of
locators, for the kernels of this package only, and:

1. writes to the first writable directory of: ``$NUMBA_CACHE_DIR``, the package's own
   ``__pycache__`` next to the kernel's module (a clone, or a writable site-packages),
   ``$XDG_CACHE_HOME`` or
   ``~/.cache`` (when there is a home), and a directory of this user's own in the
   temporary directory (refused when another user owns it or can write to it);
2. seeds that directory from the kernels shipped in that ``__pycache__``
   (compiled by ``cablespan warmup`` when the clone is set up, when the wheel is built
   and when the image is built) whenever it holds no fresh index of its own, so a fresh
   install or container loads compiled kernels instead of compiling them (6–15 s);
3. when no directory is writable at all, reads the shipped kernels in place and keeps
   whatever it must compile in memory (no caching) instead of failing the import.

An index is fresh when it was written by this numba version for the current content of
the source file (a SHA-256 of the file, whatever its modification time, so that a wheel
installed later still matches). numba itself also keys each compiled kernel by the CPU
model and features: kernels shipped from another CPU model are ignored and compiled once
on first use, then cached as above.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import pickle
import shutil
import stat
import sys
import tempfile
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parent


def shipped_dir(py_file: str) -> Path:
    """The ``__pycache__`` next to a kernel's source: where the package ships its kernels
    (each sub-package of `geometry` has its own)."""
    return Path(py_file).resolve().parent / "__pycache__"


def shipped_dirs() -> list[Path]:
    """Every directory of the package that may ship compiled kernels."""
    return sorted({shipped_dir(str(source)) for source in PACKAGE_DIR.rglob("*.py")})


@functools.cache
def _source_hash(path: str) -> bytes:
    return hashlib.sha256(Path(path).read_bytes()).digest()


@functools.cache
def _writable(directory: str) -> bool:
    """Create `directory` if needed and check that a file can be written in it."""
    try:
        os.makedirs(directory, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
    except OSError:
        return False
    return True


def _temp_cache_root() -> Path | None:
    """This user's directory in the temporary directory, or None when another user owns
    it or may write to it (a planted cache file would be code run by this process)."""
    root = Path(tempfile.gettempdir()) / f"cablespan-numba-{os.getuid()}"
    try:
        root.mkdir(mode=0o700, exist_ok=True)
        info = root.lstat()
    except OSError:
        return None
    private = not info.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and stat.S_ISDIR(info.st_mode)
    return root if info.st_uid == os.getuid() and private else None


def _fresh(index: Path, source: str) -> bool:
    """`index` (a .nbi file) was written by this numba for the current source."""
    import numba

    try:
        with index.open("rb") as f:
            version = pickle.load(f)
            if version != numba.__version__:
                return False
            stamp, _overloads = pickle.loads(f.read())
    except (OSError, EOFError, pickle.UnpicklingError, ValueError, TypeError):
        return False
    return stamp == _source_hash(source)


def _filename_base(py_func: Any, py_file: str) -> str:
    """numba's file name base of a kernel, e.g. ``distance._seg_seg-260.py311``."""
    qualname = getattr(py_func, "__qualname__", py_func.__name__)
    fullname = f"{Path(py_file).stem}.{qualname}".replace("<", "").replace(">", "")
    lineno = py_func.__code__.co_firstlineno
    abiflags = getattr(sys, "abiflags", "")
    return f"{fullname}-{lineno}.py{sys.version_info[0]}{sys.version_info[1]}{abiflags}"


def _seed(target: Path, base: str, source: str) -> None:
    """Copy the shipped cache files of one kernel into `target` unless it has a fresh
    index of its own (each file is written under a temporary name, then renamed)."""
    shipped_here = shipped_dir(source)
    shipped = shipped_here / f"{base}.nbi"
    if target.resolve() == shipped_here or _fresh(target / f"{base}.nbi", source):
        return
    if not _fresh(shipped, source):
        return
    with contextlib.suppress(OSError):
        for path in [*shipped_here.glob(f"{base}.*.nbc"), shipped]:  # the index last
            partial = target / f".{path.name}.{os.getpid()}.tmp"
            shutil.copyfile(path, partial)
            os.replace(partial, target / path.name)


def prune_stale(directory: Path | None = None) -> int:
    """Delete the cache files in `directory` (default: every ``__pycache__`` of the
    package) that no longer match their source (an old numba, an edited or moved source,
    a data file no index refers to); returns how many."""
    if directory is None:
        return sum(prune_stale(d) for d in shipped_dirs() if d.is_dir())
    removed = 0
    fresh_data: set[str] = set()
    for index in directory.glob("*.nbi"):
        source = directory.parent / f"{index.name.split('.', 1)[0]}.py"
        if source.is_file() and _fresh(index, str(source)):
            fresh_data.update(_data_files(index))
            continue
        index.unlink(missing_ok=True)
        removed += 1
    for data in directory.glob("*.nbc"):
        if data.name not in fresh_data:
            data.unlink(missing_ok=True)
            removed += 1
    return removed


def _data_files(index: Path) -> set[str]:
    with index.open("rb") as f:
        pickle.load(f)
        _stamp, overloads = pickle.loads(f.read())
    return set(overloads.values())


def candidate_dirs(py_file: str) -> list[Path]:
    """Directories a kernel of `py_file` may be cached in, in order of preference."""
    from numba.core import config
    from numba.core.caching import _CacheLocator

    subpath = _CacheLocator.get_suitable_cache_subpath(py_file)
    dirs = []
    if config.CACHE_DIR:
        dirs.append(Path(config.CACHE_DIR) / subpath)
    dirs.append(Path(py_file).parent / "__pycache__")
    home = os.environ.get("XDG_CACHE_HOME") or (
        os.path.join(os.environ["HOME"], ".cache") if os.environ.get("HOME") else ""
    )
    if home:
        dirs.append(Path(home) / "cablespan-numba" / subpath)
    temp_root = _temp_cache_root()
    if temp_root is not None:
        dirs.append(temp_root / subpath)
    return dirs


def _make_locator_class() -> type:
    from numba.core.caching import _CacheLocator

    class KernelCacheLocator(_CacheLocator):
        """numba cache locator for the kernels of `geometry` (see the module docstring)."""

        def __init__(self, py_func: Any, py_file: str, path: Path, writable: bool) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._path = path
            self.writable = writable

        def ensure_cache_path(self) -> None:
            if self.writable:
                super().ensure_cache_path()

        def get_cache_path(self) -> str:
            return str(self._path)

        def get_source_stamp(self) -> bytes:
            return _source_hash(self._py_file)

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> KernelCacheLocator | None:
            try:
                if not Path(py_file).resolve().is_relative_to(PACKAGE_DIR):
                    return None  # another package's kernel: numba's own locators
            except OSError:
                return None
            base = _filename_base(py_func, py_file)
            for directory in candidate_dirs(py_file):
                if _writable(str(directory)):
                    _seed(directory, base, py_file)
                    return cls(py_func, py_file, directory, writable=True)
            return cls(py_func, py_file, shipped_dir(py_file), writable=False)

    return KernelCacheLocator


def _skip_read_only_saves(cache_class: type) -> None:
    """Saving a kernel compiled in a process without a writable cache is skipped."""
    save = cache_class.save_overload
    if getattr(save, "_cablespan", False):
        return

    def save_overload(self: Any, sig: Any, data: Any) -> None:
        if getattr(self._impl.locator, "writable", True):
            save(self, sig, data)

    save_overload._cablespan = True  # type: ignore[attr-defined]
    cache_class.save_overload = save_overload


@functools.lru_cache(maxsize=1)
def install() -> type:
    """Put `KernelCacheLocator` first in numba's locators (idempotent); returns it."""
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
    locator = _make_locator_class()
    impl._locator_classes = [locator, *impl._locator_classes]
    _skip_read_only_saves(caching.Cache)
    return locator
