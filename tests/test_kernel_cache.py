"""Where the numba kernels are cached (geometry/kernel_cache.py) and the warm-up that
compiles them (geometry/warmup.py, ``cablespan warmup``). Each check runs in a fresh
interpreter, so that kernels compiled by other tests in this process cannot hide a miss.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOBODY = 65534

# Prints, for every kernel the warm-up reached: its cache hits and misses in this process.
REPORT = """
from cablespan.geometry.warmup import kernels, warm_up
result = warm_up()
print("uncompiled", list(result.uncompiled))
for name, d in sorted(kernels().items()):
    if d.signatures:
        hits, misses = sum(d._cache_hits.values()), sum(d._cache_misses.values())
        print(name, hits, misses, d._cache._impl.locator.get_cache_path())
"""


def python(code: str, env: dict[str, str], **kwargs) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, **kwargs
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return result


def base_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "HOME", "XDG_"))}
    env["PYTHONPATH"] = str(REPO)
    env["CABLESPAN_KERNELS"] = "jit"  # numba's cache, not the ahead-of-time module
    return env


@pytest.mark.slow
def test_warmup_compiles_every_kernel_of_the_package() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "cablespan.service.cli", "warmup"],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**base_env(), "NUMBA_CACHE_DIR": ""},
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "NOT COMPILED" not in result.stdout
    assert result.stdout.startswith("warm-up: ")
    assert int(result.stdout.split()[1]) >= 11  # kernels found in geometry/ and its sub-packages
    # the bytecode of both packages is written too (a clone has none until imported)
    assert "bytecode: written" in result.stdout
    for module in ("geometry/exact/search.py", "service/cli/verify.py", "service/http/app.py"):
        source = REPO / module
        assert Path(importlib.util.cache_from_source(str(source))).exists(), module


@pytest.mark.slow
def test_a_fresh_cache_directory_is_seeded_from_the_shipped_kernels(tmp_path: Path) -> None:
    """NUMBA_CACHE_DIR empty (a new container): every kernel loads, none compiles."""
    python(
        "from cablespan.geometry.warmup import warm_up; warm_up()",
        {**base_env(), "NUMBA_CACHE_DIR": ""},
    )
    fresh = tmp_path / "numba"
    out = python(REPORT, {**base_env(), "NUMBA_CACHE_DIR": str(fresh)}).stdout.splitlines()
    assert out[0] == "uncompiled []"
    rows = [line.split() for line in out[1:]]
    assert len(rows) >= 8
    for name, hits, misses, path in rows:
        assert (int(hits), int(misses)) >= (1, 0), name
        assert int(misses) == 0, f"{name} was compiled instead of loaded"
        assert Path(path).is_relative_to(fresh)
    assert list(fresh.rglob("*.nbi"))


SPANS = """
import sys
from cablespan.geometry import kernel_cache
if sys.argv[1] == "nothing-writable":
    kernel_cache.candidate_dirs = lambda py_file: [kernel_cache.shipped_dir(py_file)]
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.geometry.warmup import _ROBOT, _WORKSPACE, kernels
from cablespan.geometry.model.workspace import workspace_from_dict
spans = compute_spans(robot_from_dict(_ROBOT), workspace_from_dict(_WORKSPACE))
kernel = kernels()["cablespan.geometry.kernels.support.support_kernel"]
print(spans.certified, kernel._cache._impl.locator.writable, kernel._cache.cache_path)
"""


@pytest.mark.slow
def test_the_import_does_not_fail_without_a_writable_package_or_home(tmp_path: Path) -> None:
    """A read-only package (no kernels shipped), no home, no NUMBA_CACHE_DIR, an unwritable
    cwd, as an unprivileged user: the kernels are cached in the user's own temporary
    directory; and with no writable location at all they compile in memory (no caching)
    instead of failing the import."""
    setpriv = shutil.which("setpriv")
    if os.geteuid() != 0 or setpriv is None:
        pytest.skip("needs root and setpriv to run as an unprivileged user")
    package = tmp_path / "pkg"
    # The installed layout: geometry/ and service/ inside cablespan/.
    skip = shutil.ignore_patterns("__pycache__")
    shutil.copytree(REPO / "cablespan", package / "cablespan", ignore=skip)
    for name in ("geometry", "service"):
        shutil.copytree(REPO / name, package / "cablespan" / name, ignore=skip)
    for path in [tmp_path, *tmp_path.rglob("*")]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    caps = "+dac_read_search"  # read the interpreter under /root (mode 700); write nothing
    prefix = [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
    prefix += [f"--inh-caps={caps}", f"--ambient-caps={caps}", "--", sys.executable, "-c"]
    env = {**base_env(), "PYTHONPATH": str(package)}
    outputs = []
    try:
        for case in ("temp-dir", "nothing-writable"):
            result = subprocess.run(
                [*prefix, SPANS, case],
                capture_output=True,
                text=True,
                env=env,
                cwd=package,
                timeout=300,
            )
            assert result.returncode == 0, result.stdout + result.stderr
            outputs.append(result.stdout.split())
    finally:
        for path in [tmp_path, *tmp_path.rglob("*")]:
            path.chmod(0o755 if path.is_dir() else 0o644)
    temp_root = Path(tempfile.gettempdir()) / f"cablespan-numba-{NOBODY}"
    certified, writable, path = outputs[0]
    assert (certified, writable) == ("True", "True")
    assert Path(path).is_relative_to(temp_root)
    shutil.rmtree(path, ignore_errors=True)
    certified, writable, path = outputs[1]
    assert (certified, writable) == ("True", "False")
    assert Path(path) == package / "cablespan" / "geometry" / "kernels" / "__pycache__"
    assert not list(package.rglob("*.nbi"))
