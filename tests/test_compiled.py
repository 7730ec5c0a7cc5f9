"""The kernels compiled ahead of time (geometry/compiled.py, geometry/compiled_build.py).

`make` builds the module (``cablespan warmup``); these tests check that it is used, that it
computes numba's own bits, that its argument check is numba's typing exactly, and that a
stale or absent module leaves numba's dispatchers in place. Each process-level check runs
in a fresh interpreter, since this one may already have switched to numba."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cablespan.geometry import compiled
from support.json_results import without_seconds

REPO = Path(__file__).resolve().parents[1]
STALE_HINT = "the ahead-of-time kernels are missing or stale: run `cablespan warmup`"


def run(code: str, *args: str, **env: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k != compiled.MODE_VARIABLE}
    environment.update(env)
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        env=environment,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return done


def last_json(done: subprocess.CompletedProcess):
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_module_is_built_and_fresh():
    manifest = json.loads((compiled.AOT_DIR / compiled.MANIFEST).read_text())
    assert manifest["fingerprint"] == compiled.fingerprint(), STALE_HINT
    exported = set(manifest["exports"])
    # the kernels that Python calls on the stabilizer's exact clearance, at least
    for name in (
        "cablespan.geometry.kernels.distance.segments_tree_nearest",
        "cablespan.geometry.kernels.extremes.swept_extremes",
        "cablespan.geometry.exact.planes.tilt_planes",
        "cablespan.geometry.exact.planes.plane_bounds",
        "cablespan.geometry.kernels.support.support_kernel",
        "cablespan.geometry.model.sweep.axis_turns",
        "cablespan.geometry.spans.membership._membership_kernel",
    ):
        assert name in exported, name


CLI_REPORT = """
import io, contextlib, json, sys
from cablespan.service.cli import main
with contextlib.redirect_stdout(io.StringIO()) as out:
    main(sys.argv[1:])
from cablespan.geometry import compiled
print(json.dumps({
    "mode": compiled.mode(),
    "fallbacks": compiled.fallbacks(),
    "numba": sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "llvmlite")),
    "result": json.loads(out.getvalue()),
}))
"""

STABILIZER = ["verify", "--mode", "exact", "--clearance", "--tolerance", "1e-4", "--json"]


@pytest.mark.slow
def test_the_command_line_runs_without_numba_and_gives_numba_s_results():
    """The stabilizer's exact clearance: no numba module loaded, no call left to numba's
    dispatcher, and the same JSON (seconds aside) as with numba's JIT only."""
    ahead = last_json(run(CLI_REPORT, *STABILIZER))
    assert ahead["mode"] == "aot", STALE_HINT
    assert ahead["fallbacks"] == []
    assert ahead["numba"] == []
    jit = last_json(run(CLI_REPORT, *STABILIZER, **{compiled.MODE_VARIABLE: "jit"}))
    assert jit["mode"] == "jit"
    assert "numba" in jit["numba"]
    assert without_seconds(ahead["result"]) == without_seconds(jit["result"])


# Every ahead-of-time call of the warm-up problem, then each again through numba's own
# dispatcher on copies of the same arguments: results and arrays written, bit for bit.
EVERY_EXPORT = """
import json, sys
import numpy as np
from cablespan.geometry import compiled
from cablespan.geometry import warmup

warmup.kernel_modules()  # every kernel defined
assert compiled.mode() == "aot"
calls = {}
def spy(record, wrapper):
    def call(*args):
        if len(calls.setdefault(record.name, [])) < 40:
            before = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
            out = wrapper(*args)
            calls[record.name].append((before, list(args), out))
            return out
        return wrapper(*args)
    return call
spies = {id(r.wrapper): spy(r, r.wrapper) for r in compiled.records().values() if r.wrapper}
patched = []
for name, module in list(sys.modules.items()):
    if name.startswith("cablespan."):
        for attr, value in list(vars(module).items()):
            if id(value) in spies:
                patched.append((module, attr, value))
                setattr(module, attr, spies[id(value)])
warmup.warm_up()
assert compiled.fallbacks() == [], compiled.fallbacks()
for module, attr, value in patched:
    setattr(module, attr, value)
compiled.switch_to_jit()  # numba's dispatchers from here on

def same(a, b):
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(same, a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and (
            np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes())
    return type(a) is type(b) and (a == b or (a != a and b != b))

checked = {}
records = compiled.records()
for name, entries in calls.items():
    dispatcher = records[name].dispatcher
    for before, after, out in entries:
        args = [a.copy() if isinstance(a, np.ndarray) else a for a in before]
        again = dispatcher(*args)
        assert same(out, again), name
        for x, y in zip(after, args):
            if isinstance(x, np.ndarray):
                assert same(x, y), name + " (an argument it writes)"
    checked[name] = len(entries)
print(json.dumps(checked))
"""


@pytest.mark.slow
def test_every_export_computes_numba_s_bits_on_the_warm_up_problem():
    checked = last_json(run(EVERY_EXPORT))
    manifest = json.loads((compiled.AOT_DIR / compiled.MANIFEST).read_text())
    called_from_python = set(checked)
    assert len(called_from_python) >= 15
    assert called_from_python <= set(manifest["exports"])
    assert sum(checked.values()) >= 200


SAMPLES = [
    np.zeros(3),
    np.zeros((3, 4)),
    np.zeros((3, 4))[:, ::2],  # neither C nor F
    np.zeros((3, 4), order="F"),
    np.zeros((2, 3, 4)),
    np.zeros(3, dtype=np.int64),
    np.zeros(3, dtype=np.int32),
    np.zeros(3, dtype=np.float32),
    np.zeros(3, dtype=bool),
    np.zeros(3).astype(">f8"),
    np.zeros(0),
    np.frombuffer(bytes(24), dtype=np.float64),  # read-only
    np.frombuffer(bytes(25), dtype=np.float64, count=3, offset=1),  # unaligned, read-only
    np.zeros((1, 3))[0],
    1.5,
    np.float64(2.0),
    np.float32(2.0),
    3,
    np.int64(3),
    np.int32(3),
    2**63,
    -(2**63),
    True,
    np.bool_(False),
    None,
    "text",
    (np.zeros(2), 1.0),
    (np.zeros(2), np.zeros((2, 2))),
    (),
]


def test_the_argument_check_is_numba_s_typing_exactly():
    """For every sample value and every argument type a manifest can name, the generated
    check passes exactly when numba's own type of the value is that type."""
    numba = pytest.importorskip("numba")
    specs = []
    for value in SAMPLES:
        try:
            spec = compiled.describe(numba.typeof(value))
        except Exception:  # a type numba refuses (a big-endian array)
            spec = None
        if spec is not None and spec not in specs:
            specs.append(spec)
    assert len(specs) >= 12
    for spec in specs:
        names = dict(compiled.CHECK_NAMES)
        check = compiled._check(spec, "value", names)
        test = eval(compile(f"lambda value: {check}", "<check>", "eval"), names)
        for value in SAMPLES:
            try:
                typed = compiled.describe(numba.typeof(value))
            except Exception:
                typed = None
            assert bool(test(value)) == (typed == spec), (spec, value)


OTHER_TYPES = """
import json
import numpy as np
from cablespan.geometry import compiled
from cablespan.geometry.kernels import distance
rng = np.random.default_rng(3)
wide = rng.normal(size=(40, 6))
offsets, point = rng.normal(size=40), rng.normal(size=3)
a = distance.max_excess(np.ascontiguousarray(wide[:, :3]), offsets, point)
assert compiled.fallbacks() == []
b = distance.max_excess(wide[:, :3], offsets, point)  # a strided view
print(json.dumps({"same": a == b, "fallbacks": compiled.fallbacks(), "mode": compiled.mode()}))
"""


def test_arguments_of_another_layout_go_to_numba_s_dispatcher():
    """A strided view where the export takes a C-contiguous array: numba's dispatcher
    computes it (the same value), and later calls go on from numba."""
    done = last_json(run(OTHER_TYPES))
    assert done == {
        "same": True,
        "fallbacks": ["cablespan.geometry.kernels.distance.max_excess"],
        "mode": "jit",
    }


@pytest.mark.slow
def test_a_module_built_for_other_sources_is_not_used(tmp_path: Path):
    """A copy of the package finds its module; the same copy with one source file edited
    (even a comment) runs numba's dispatchers instead."""
    package = tmp_path / "cablespan"
    shutil.copytree(REPO / "cablespan", package, ignore=shutil.ignore_patterns("__pycache__"))
    ignore = shutil.ignore_patterns("*.pyc", "*.nbi", "*.nbc")
    for name in ("geometry", "service"):
        shutil.copytree(REPO / name, package / name, ignore=ignore)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "import cablespan.geometry.kernels.distance\n"
        "from cablespan.geometry import compiled\n"
        "print(compiled.mode(), compiled.__file__)\n"
    )
    fresh = run(code, str(tmp_path)).stdout.split()
    assert fresh == ["aot", str(package / "geometry" / "compiled.py")]
    with (package / "geometry" / "tolerances.py").open("a") as f:
        f.write("# edited\n")
    assert run(code, str(tmp_path)).stdout.split()[0] == "jit"
