"""Cold start: the first exact answer of a fresh install, start-up included (issue 11).

Each case times one new process running ``cablespan verify --mode exact`` (CoGiRo, the
shipped stabilizer, exact decide: the README's first exact answer) from its start to its
exit, first on a fresh install (the first call) and then again (a later call):

* ``baseline``: a fresh clone of the start commit (``e478e3b``), no warm-up: numba
  compiles every kernel on the first call (today's figure);
* ``clone``: a fresh clone of this commit, then ``cablespan warmup`` (what ``make`` does);
* ``wheel``: the wheel (built after a warm-up, so it carries the kernels) installed with
  pip into a fresh venv;
* ``image``: the image emulated on the host (the real image is built and run by
  tests/test_image.py): that venv made read-only, run as an unprivileged user without a
  home directory, an empty ``NUMBA_CACHE_DIR``.

``--ratio`` measures instead the whole command line against its in-process warm figure
(issue 17: at most 1.5×), this tree beside the baseline ``RATIO_BASELINE`` (a ``git
archive`` under /tmp, its kernels compiled by an untimed first call), the two trees
alternately in the same run: for ``cablespan verify --mode exact --clearance
--tolerance 0.0001`` (the stabilizer's 24 pairs to 0.1 mm) and ``cablespan spans``, one
new process running the tree's own ``python -m cablespan.service.cli`` from start to
exit, against the same command called twice in one process, the second call timed
(imports done, kernels loaded). Each process finds its tree's packages when it first
imports them (`bench_arms.find_tree`), as an installed console script does: numpy,
numba and the rest load within the command line's own start-up. CPU seconds (user +
system) are the figures; each is the median of ``--repeats`` processes (and, as the
least figure is the one the machine's other jobs added least to, the ratio of the least
of each beside it), the machine reference and the load average beside it. The JSON
outputs of both trees (``--json``, without their seconds) must be the same bytes, or
the run fails. Beside them, each repeat times the **library floor** of each command: one
new process that imports, in the same order, every module the command's own process had
loaded when it exited except cablespan's (numpy, numba, scipy, pydantic, rich, FCL and
the standard library's), then, where the command itself loads numba, runs numba's
one-time start-up on a one-line kernel from numba's cache (a tree whose kernels run from
the module compiled ahead of time loads no numba); the ratio it prints is what a command
line adding nothing of its own (no module, no kernel, no first-call work) would have
against this tree's warm figure.
Results in benchmarks/results/coldstart_ratio.json.

Third-party packages come from this checkout's .venv (a ``.pth`` line or PYTHONPATH), so
only cablespan itself is fresh. Run: ``.venv/bin/python benchmarks/bench_coldstart.py``;
results in benchmarks/results/coldstart.json. Target: first call <= 2 s in every case.
Each figure is wall time and CPU time (user + system) of the process: on the shared
2-core machine the wall time grows with the load, the CPU time hardly.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import stat
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HERE = REPO / "benchmarks"
sys.path.insert(0, str(HERE))
from bench_arms import baseline_tree  # noqa: E402
from machine import machine  # noqa: E402

RATIO_BASELINE = "183ba42"  # main when session 11's start-up round began (32852cd in session 10)
RATIO_RESULTS = REPO / "benchmarks" / "results" / "coldstart_ratio.json"
RATIO_TARGET = 1.5
RATIO_CALLS = {
    "verify_exact_clearance": ["verify", "--mode", "exact", "--clearance", "--tolerance", "0.0001"],
    "spans": ["spans"],
}
BASELINE_COMMIT = "e478e3b"
RESULTS = REPO / "benchmarks" / "results" / "coldstart.json"
NOBODY = 65534
# The same call in every case: the CLI's main, exact mode, defaults.
CALL = "import sys; from service.cli import main; sys.exit(main(['verify', '--mode', 'exact']))"
TARGET_S = 2.0


def clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PYTHON"))}
    env.update(extra)
    return env


def run_timed(
    command: list[str], env: dict[str, str], cwd: Path | None = None
) -> tuple[subprocess.CompletedProcess, float, float]:
    """One process (output captured as text), its wall seconds and its CPU seconds
    (user + system, of it and of the children it waited for): on a shared machine the
    CPU time is the figure that does not depend on what else runs."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return done, wall, cpu


def timed(command: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one verify process (`run_timed`)."""
    result, elapsed, cpu = run_timed(command, env, cwd)
    if result.returncode != 0 or "verdicts:" not in result.stdout:
        raise RuntimeError(f"{command} failed:\n{result.stdout}\n{result.stderr}")
    return elapsed, cpu


def first_and_later(command: list[str], cwd: Path, env: dict[str, str]) -> dict[str, float]:
    first_s, first_cpu_s = timed(command, cwd, env)
    later_s, later_cpu_s = timed(command, cwd, env)
    return {
        "first_s": first_s,
        "first_cpu_s": first_cpu_s,
        "later_s": later_s,
        "later_cpu_s": later_cpu_s,
    }


def clone(commit: str, target: Path) -> Path:
    if commit == "HEAD":  # this checkout's commit (a worktree's HEAD is not the clone's)
        commit = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "HEAD"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    subprocess.run(["git", "clone", "-q", "--no-checkout", str(REPO), str(target)], check=True)
    subprocess.run(["git", "-C", str(target), "checkout", "-q", commit], check=True)
    return target


def case_clone(root: Path, commit: str, warm: bool) -> dict[str, float]:
    source = clone(commit, root / f"clone-{commit}")
    env = clean_env(PYTHONPATH=str(source))
    if warm:
        warm_start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "cablespan.service.cli", "warmup"], cwd=source, env=env,
            check=True,
            capture_output=True,
        )  # fmt: skip
        warm_s = time.perf_counter() - warm_start
    row = first_and_later([sys.executable, "-c", CALL], source, env)
    return {**row, **({"warmup_s": warm_s} if warm else {})}


def build_wheel(root: Path) -> Path:
    source = clone("HEAD", root / "wheel-src")
    env = clean_env(PYTHONPATH=str(source), NUMBA_CACHE_DIR="")
    subprocess.run(
        [sys.executable, "-m", "cablespan.service.cli", "warmup"], cwd=source, env=env, check=True,
        capture_output=True,
    )  # fmt: skip
    wheels = root / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--wheel-dir",
            str(wheels),
            str(source),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheels.glob("cablespan-*.whl")
    return wheel


def fresh_venv(root: Path, wheel: Path, name: str) -> Path:
    venv = root / name
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "-q",
            "--no-deps",
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    Path(site, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return venv


def case_wheel(root: Path, wheel: Path) -> dict[str, float]:
    venv = fresh_venv(root, wheel, "venv-wheel")
    python = str(venv / "bin" / "python")
    env = clean_env()
    return first_and_later([python, "-c", CALL], root, env)


def case_image(root: Path, wheel: Path) -> dict[str, float]:
    venv = fresh_venv(root, wheel, "venv-image")
    cache, workdir = root / "numba-cache", root / "srv"
    cache.mkdir()
    workdir.mkdir(mode=0o555)
    subprocess.run(["chmod", "-R", "a-w", str(venv)], check=True)
    env = {k: v for k, v in clean_env(NUMBA_CACHE_DIR=str(cache)).items() if k != "HOME"}
    command = [str(venv / "bin" / "python"), "-c", CALL]
    setpriv = shutil.which("setpriv")
    if os.geteuid() == 0 and setpriv:
        os.chown(cache, NOBODY, NOBODY)
        caps = "+dac_read_search"
        command = [
            *(setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"),
            *(f"--inh-caps={caps}", f"--ambient-caps={caps}", "--"),
            *command,
        ]
    return first_and_later(command, workdir, env)


def _tree_prologue(root: Path, argv: list[str]) -> str:
    """Python source that imports cablespan from the source tree ``root`` with ``argv``
    as its command line."""
    return (
        "import sys; from pathlib import Path; "
        f"sys.path.insert(0, {str(HERE)!r}); from bench_arms import find_tree; "
        f"find_tree(Path({str(root)!r})); sys.path.pop(0); "
        f"sys.argv = ['cablespan', *{argv!r}]; "
    )


def tree_process(root: Path, argv: list[str]) -> dict:
    """One new process running tree ``root``'s own ``python -m cablespan.service.cli``
    (its ``__main__``, so its own way of exiting) on ``argv``: CPU and wall seconds,
    exit code and output."""
    main_file = root / "service" / "cli" / "__main__.py"
    code = _tree_prologue(root, argv) + f"import runpy; runpy.run_path({str(main_file)!r})"
    done, wall, cpu = run_timed([sys.executable, "-c", code], clean_env())
    if done.returncode not in (0, 1):
        raise RuntimeError(f"{argv} failed in {root}:\n{done.stdout}\n{done.stderr}")
    return {"cpu_s": cpu, "wall_s": wall, "exit": done.returncode, "stdout": done.stdout}


def tree_warm(root: Path, argv: list[str]) -> dict:
    """The same command twice in one process of tree ``root``, the second call timed."""
    code = _tree_prologue(root, argv) + (
        "import io, contextlib, time; from cablespan.service.cli import main\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out): main(sys.argv[1:])\n"
        "t, c = time.perf_counter(), time.process_time()\n"
        "with contextlib.redirect_stdout(out): main(sys.argv[1:])\n"
        "print(time.perf_counter() - t, time.process_time() - c)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=clean_env(), capture_output=True, text=True, check=True
    )
    wall, cpu = (float(v) for v in done.stdout.split()[-2:])
    return {"cpu_s": cpu, "wall_s": wall}


def without_seconds(value):
    """A JSON result without its durations (the one part that may differ run to run)."""
    if isinstance(value, dict):
        return {
            k: without_seconds(v)
            for k, v in value.items()
            if k not in ("timing", "elapsed_s", "seconds") and not k.endswith("_ms")
        }
    if isinstance(value, list):
        return [without_seconds(v) for v in value]
    return value


def loaded_modules(root: Path, argv: list[str], out: Path) -> list[str]:
    """The modules a new process of tree ``root`` running ``argv`` has loaded when it
    exits, in the order they were imported, without this package's own (written to
    ``out`` by an exit handler: `exit_now` runs them)."""
    code = _tree_prologue(root, argv) + (
        "import atexit, json\n"
        "def _dump():\n"
        f"    names = [n for n in list(sys.modules) if not n.startswith(('cablespan', "
        f"'__main__', '__editable__', 'bench_arms', 'machine', '<'))]\n"
        f"    open({str(out)!r}, 'w').write(json.dumps(names))\n"
        "atexit.register(_dump)\n"
        f"import runpy; runpy.run_path({str(root / 'service' / 'cli' / '__main__.py')!r})"
    )
    done = subprocess.run([sys.executable, "-c", code], env=clean_env(), capture_output=True)
    if done.returncode not in (0, 1):
        raise RuntimeError(f"{argv} failed in {root}: {done.stderr.decode()[-2000:]}")
    return json.loads(out.read_text())


# A process that imports ``names`` in order (the modules another process had loaded, not
# cablespan's) then runs numba's one-time start-up through a one-line cached kernel.
_FLOOR = """
import gc, importlib, os, sys
gc.disable()
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
names = {names!r}
missed = 0
for name in names:
    if name in sys.modules:
        continue
    try:
        importlib.import_module(name)
    except Exception:
        missed += 1
sys.path.insert(0, {kernel_dir!r})
if {start_numba!r}:
    import numpy, floor_kernel
    floor_kernel.one(numpy.zeros(1))
print(len(names), missed, flush=True)
os._exit(0)
"""


def write_floor_kernel(work: Path) -> None:
    """The floor's one-line kernel, written once: numba's cache index keys on its
    source file's time stamp, so writing it again would make the next process compile
    it rather than load it."""
    (work / "floor_kernel.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef one(x):\n    return x[0] + 1.0\n"
    )


def library_floor(names: list[str], work: Path, start_numba: bool) -> dict:
    """CPU and wall seconds of one new process that loads only the libraries of a
    command (`loaded_modules`; this package's modules and kernels left out) and, with
    ``start_numba``, runs numba's one-time start-up (its typing and lowering
    registries, paid at the first kernel a process runs) on the one-line kernel of
    `write_floor_kernel` from numba's cache in ``work``: the least any command line on
    these libraries spends before its own work."""
    code = _FLOOR.format(names=names, kernel_dir=str(work), start_numba=start_numba)
    env = clean_env(NUMBA_CACHE_DIR=str(work / "numba-cache"))
    done, wall, cpu = run_timed([sys.executable, "-c", code], env)
    if done.returncode != 0:
        raise RuntimeError(f"the library floor failed:\n{done.stderr[-2000:]}")
    total, missed = (int(v) for v in done.stdout.split()[-2:])
    return {"cpu_s": cpu, "wall_s": wall, "modules": total, "not_importable": missed}


def ratio_main(repeats: int, baseline: Path) -> None:
    trees = {"current": REPO, "baseline": baseline_tree(baseline, RATIO_BASELINE)}
    for root in trees.values():  # untimed: a tree without cached kernels compiles them
        for argv in RATIO_CALLS.values():
            tree_process(root, argv)
    work = Path(tempfile.mkdtemp(prefix="cablespan-floor-"))
    libraries = {
        name: loaded_modules(REPO, argv, work / f"{name}.json")
        for name, argv in RATIO_CALLS.items()
    }
    write_floor_kernel(work)
    for names in libraries.values():  # untimed: numba compiles the one-line kernel once
        library_floor(names, work, True)
    results: dict = {"target": RATIO_TARGET, "baseline_commit": RATIO_BASELINE, "calls": {}}
    for name, argv in RATIO_CALLS.items():
        json_out = {
            tree: json.loads(tree_process(root, [*argv, "--json"])["stdout"])
            for tree, root in trees.items()
        }
        # The same values (Python's ==, so a zero's sign aside: the penetration
        # direction of a tree since 2026-12-24 writes 0.0 where Qhull's facet had -0.0).
        same = without_seconds(json_out["current"]) == without_seconds(json_out["baseline"])
        if not same:
            raise RuntimeError(f"{name}: the JSON results of the two trees differ")
        runs: dict[str, dict[str, list]] = {t: {"process": [], "warm": []} for t in trees}
        floors: dict[str, list] = {"imports": [], "imports_and_numba": []}
        first_lines: dict[str, str] = {}
        for _ in range(repeats):  # the trees alternately, so both see the same load
            for tree, root in trees.items():
                m = machine()
                proc = tree_process(root, argv)
                runs[tree]["process"].append({**proc, "machine": m, "stdout": None})
                first_lines[tree] = proc["stdout"].splitlines()[0]
                runs[tree]["warm"].append({**tree_warm(root, argv), "machine": machine()})
            for kind, start_numba in (("imports", False), ("imports_and_numba", True)):
                # numba's start-up only where the command itself loads numba (a tree whose
                # kernels run from the module compiled ahead of time does not)
                start_numba = start_numba and "numba" in libraries[name]
                floors[kind].append(library_floor(libraries[name], work, start_numba))
        row = {"json_identical": same}
        warm_best = min(x["cpu_s"] for x in runs["current"]["warm"])
        warm_median = statistics.median(x["cpu_s"] for x in runs["current"]["warm"])
        floor = {}
        for kind, values in floors.items():
            median = statistics.median(x["cpu_s"] for x in values)
            least = min(x["cpu_s"] for x in values)
            floor[kind] = {
                "cpu_s": median,
                "least_cpu_s": least,
                # the ratio a command line that added nothing to these libraries would have
                "ratio_cpu": (warm_median + median) / warm_median,
                "ratio_best_cpu": (warm_best + least) / warm_best,
                "modules": values[0]["modules"],
                "not_importable": values[0]["not_importable"],
                "runs": values,
            }
        row["library_floor"] = floor
        for tree, r in runs.items():
            process = statistics.median(x["cpu_s"] for x in r["process"])
            warm = statistics.median(x["cpu_s"] for x in r["warm"])
            best_process = min(x["cpu_s"] for x in r["process"])
            best_warm = min(x["cpu_s"] for x in r["warm"])
            row[tree] = {
                "process_cpu_s": process,
                "warm_cpu_s": warm,
                "ratio_cpu": process / warm,
                # the least CPU of each (what the other jobs on the machine added least to)
                "best_process_cpu_s": best_process,
                "best_warm_cpu_s": best_warm,
                "ratio_best_cpu": best_process / best_warm,
                # each process against the warm call timed right after it, the median of
                # those ratios: what a slow drift of the machine's speed moves least
                "ratio_paired_cpu": statistics.median(
                    a["cpu_s"] / b["cpu_s"] for a, b in zip(r["process"], r["warm"], strict=True)
                ),
                "first_line": first_lines[tree],
                "runs": r,
            }
        results["calls"][name] = row
    print("whole command line against its in-process warm figure, CPU seconds (median of "
          f"{repeats}); target <= {RATIO_TARGET}x")  # fmt: skip
    for name, row in results["calls"].items():
        for tree in trees:
            r = row[tree]
            refs = [x["machine"]["reference_loop_s"] for x in r["runs"]["process"]]
            loads = [x["machine"]["load_average"][0] for x in r["runs"]["process"]]
            print(
                f"{name:24} {tree:8} process {r['process_cpu_s']:.2f} s, warm "
                f"{r['warm_cpu_s']:.2f} s, ratio {r['ratio_cpu']:.2f} (least of each "
                f"{r['best_process_cpu_s']:.2f}, {r['best_warm_cpu_s']:.2f} s: "
                f"{r['ratio_best_cpu']:.2f}; paired {r['ratio_paired_cpu']:.2f}) | reference loop "
                f"{min(refs):.3f}-{max(refs):.3f} s, load {min(loads):.1f}-{max(loads):.1f}"
            )
            print(f"{'':24} {tree:8} {r['first_line'][:150]}")
        for kind, f in row["library_floor"].items():
            print(
                f"{name:24} floor    {kind}: {f['cpu_s']:.2f} s (least {f['least_cpu_s']:.2f} s; "
                f"{f['modules']} modules, {f['not_importable']} not importable alone): the "
                f"ratio with nothing of cablespan's {f['ratio_cpu']:.2f} "
                f"(least {f['ratio_best_cpu']:.2f})"
            )
        print(f"{name:24} JSON results identical: {row['json_identical']}")
    shutil.rmtree(work, ignore_errors=True)
    RATIO_RESULTS.write_text(json.dumps(results, indent=2) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratio", action="store_true", help="the 1.5x start-up ratio only")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", type=Path, default=Path(f"/tmp/cablespan-{RATIO_BASELINE}"))
    args = parser.parse_args()
    if args.ratio:
        ratio_main(args.repeats, args.baseline)
        return
    root = Path(tempfile.mkdtemp(prefix="cablespan-coldstart-"))
    os.chmod(root, 0o755)
    try:
        results = {"baseline": case_clone(root, BASELINE_COMMIT, warm=False)}
        results["clone"] = case_clone(root, "HEAD", warm=True)
        wheel = build_wheel(root)
        results["wheel"] = case_wheel(root, wheel)
        results["image"] = case_image(root, wheel)
    finally:
        for path in root.rglob("*"):
            if path.is_dir() and not path.is_symlink():
                path.chmod(path.stat().st_mode | stat.S_IWUSR)
        shutil.rmtree(root, ignore_errors=True)
    load = os.getloadavg()[0]
    print("first exact answer, start-up included (cablespan verify --mode exact)")
    print(f"load average at the end: {load:.1f} on {os.cpu_count()} cores; wall (CPU) seconds")
    print(f"{'case':10} {'first call':>15} {'later call':>15}  target <= {TARGET_S:g} s")
    for name, row in results.items():
        ok = row["first_cpu_s"] <= TARGET_S
        mark = "" if name == "baseline" else ("  ok (CPU)" if ok else "  MISSED")
        first = f"{row['first_s']:.2f} ({row['first_cpu_s']:.2f})"
        later = f"{row['later_s']:.2f} ({row['later_cpu_s']:.2f})"
        print(f"{name:10} {first:>15} {later:>15}{mark}")
    summary = {"target_s": TARGET_S, "load_average": load, "cases": results}
    RESULTS.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
