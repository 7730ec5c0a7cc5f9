"""The container image, without a Docker engine: hadolint, the lock file, and the image's
start-up reproduced from a fresh venv.

`test_the_image_starts_as_a_user_without_home_from_a_read_only_venv` does what the
Dockerfile does, with the Dockerfile's own ENV, USER, WORKDIR, VOLUME and CMD (parsed
from it, so the two cannot drift): it builds the wheel from a copy of the sources
(carrying the kernels ``make`` compiled, as the image's builder stage does), installs it
into a fresh venv, runs ``cablespan warmup`` as the image build does, makes the venv
read-only (``chmod -R a-w``), and starts the CMD as an unprivileged user with no home
directory, in an unwritable working directory, with only the image's ENV (paths of the
image mapped to temporary directories). When the tests run as root and ``setpriv`` is
available, the server runs as uid/gid 65534 with only CAP_DAC_READ_SEARCH (read any
file, write none: the interpreter lives under /root, mode 700, on these machines), so the
read-only site-packages is enforced by the kernel; otherwise the test runs as the current
user with HOME unset and an unwritable working directory, and says so in its output.
Third-party packages come from this venv through a ``.pth`` line (not re-downloaded);
the package itself and ``uvicorn`` (the CMD's program) are installed into the fresh venv.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import stat
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from pathlib import Path

import httpx
import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from support.live_server import free_port

pytestmark = [pytest.mark.service, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
DOCKERFILE = REPO / "Dockerfile"
LOCK = REPO / "requirements.lock"
# Paths of the image, mapped to temporary directories by the venv check.
IMAGE_VENV = "/opt/cablespan"
IMAGE_CACHE = "/var/cache/cablespan"
IMAGE_DATA = "/data"
NOBODY = 65534


def hadolint() -> str:
    path = Path(sys.executable).parent / "hadolint"
    return str(path) if path.exists() else shutil.which("hadolint") or "hadolint"


def test_dockerfile_passes_hadolint() -> None:
    result = subprocess.run(
        [hadolint(), "--no-color", str(DOCKERFILE)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout == ""


def test_hadolint_does_fail_on_a_bad_dockerfile(tmp_path: Path) -> None:
    """The lint above is not vacuous: the old image's mistakes are reported."""
    bad = tmp_path / "Dockerfile"
    bad.write_text(
        "FROM python:3.11-slim\nRUN pip install cablespan\nCMD uvicorn cablespan.service.app:app\n"
    )
    result = subprocess.run([hadolint(), "--no-color", str(bad)], capture_output=True, text=True)
    assert result.returncode == 1
    assert "DL3013" in result.stdout  # pip install without a version
    assert "DL3025" in result.stdout  # shell-form CMD


def lock_pins() -> dict[str, tuple[str, int]]:
    """requirements.lock: name -> (version, number of hashes)."""
    pins: dict[str, tuple[str, int]] = {}
    for block in re.split(r"\n(?=\S)", LOCK.read_text()):
        match = re.match(r"([A-Za-z0-9_.\-]+)==(\S+)", block)
        if match:
            pins[canonicalize_name(match[1])] = (match[2], block.count("--hash=sha256:"))
    return pins


def test_the_lock_pins_every_dependency_with_hashes() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    pins = lock_pins()
    needed = project["dependencies"] + project["optional-dependencies"]["build"]
    for text in needed:
        requirement = Requirement(text)
        name = canonicalize_name(requirement.name)
        assert name in pins, f"{name} is not in requirements.lock: run `make lock`"
        version, hashes = pins[name]
        assert requirement.specifier.contains(version, prereleases=True), (
            f"requirements.lock pins {name}=={version}, outside {requirement.specifier}: "
            "run `make lock`"
        )
        assert hashes >= 1, f"{name} has no hash in requirements.lock"
    assert all(hashes >= 1 for _version, hashes in pins.values())


# ---------------------------------------------------------------- the Dockerfile


def final_stage() -> list[tuple[str, str]]:
    """(instruction, arguments) of the Dockerfile's last stage, continuations joined."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    lines = [
        ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")
    ]
    stages: list[list[tuple[str, str]]] = []
    for line in lines:
        word, _, rest = line.partition(" ")
        if word.upper() == "FROM":
            stages.append([])
        elif stages:
            stages[-1].append((word.upper(), rest.strip()))
    return stages[-1]


def image_config() -> dict:
    env: dict[str, str] = {}
    config: dict = {"env": env}
    for word, rest in final_stage():
        if word == "ENV":
            for pair in shlex.split(rest):
                key, _, value = pair.partition("=")
                env[key] = value
        elif word in ("CMD", "VOLUME"):
            config[word.lower()] = json.loads(rest)
        elif word in ("USER", "WORKDIR"):
            config[word.lower()] = rest
    return config


def test_the_image_runs_as_a_numeric_non_root_user_with_exec_form_cmd() -> None:
    config = image_config()
    uid, _, gid = config["user"].partition(":")
    assert uid.isdigit() and int(uid) != 0 and gid.isdigit()
    assert config["cmd"][:2] == ["uvicorn", "cablespan.service.app:app"]
    assert "--timeout-graceful-shutdown" in config["cmd"]
    assert config["volume"] == [IMAGE_DATA]
    assert config["env"]["CABLESPAN_DATA_DIR"] == IMAGE_DATA
    assert config["env"]["NUMBA_CACHE_DIR"].startswith(IMAGE_CACHE)
    assert config["env"]["PATH"].startswith(f"{IMAGE_VENV}/bin:")


# ---------------------------------------------------------------- the venv image check


def copy_sources(target: Path) -> None:
    """What the image's builder stage gets: the sources and the compiled kernels
    (``make`` ran ``cablespan warmup`` in this clone), without tests or caches."""
    skip = {".git", ".venv", "tests", "benchmarks", "build", "dist", "node_modules"}

    def ignore(directory: str, names: list[str]) -> set[str]:
        dropped = {n for n in names if n in skip or n.endswith((".egg-info", ".pyc"))}
        return dropped | {n for n in names if n.startswith((".pytest", ".hypothesis", ".ruff"))}

    shutil.copytree(REPO, target, ignore=ignore)


def run(args: list[str], **kwargs) -> subprocess.CompletedProcess:
    result = subprocess.run(args, capture_output=True, text=True, timeout=300, **kwargs)
    assert result.returncode == 0, f"{args}:\n{result.stdout}\n{result.stderr}"
    return result


def unprivileged(command: list[str]) -> tuple[list[str], str]:
    """The command as uid 65534 with CAP_DAC_READ_SEARCH (see the module docstring)."""
    setpriv = shutil.which("setpriv")
    if os.geteuid() == 0 and setpriv:
        caps = "+dac_read_search"
        prefix = [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
        prefix += [f"--inh-caps={caps}", f"--ambient-caps={caps}", "--"]
        return prefix + command, f"uid {NOBODY}"
    return command, f"uid {os.geteuid()} (simulated: HOME unset, unwritable cwd)"


def test_the_image_starts_as_a_user_without_home_from_a_read_only_venv() -> None:
    root = Path(tempfile.mkdtemp(prefix="cablespan-image-"))
    os.chmod(root, 0o755)
    try:
        check_image(root)
    finally:
        for path in root.rglob("*"):  # give the write bits back so it can be removed
            if path.is_dir() and not path.is_symlink():
                path.chmod(path.stat().st_mode | stat.S_IWUSR)
        root.chmod(0o755)
        shutil.rmtree(root, ignore_errors=True)


def check_image(root: Path) -> None:
    config = image_config()
    sources, wheels, venv = root / "src", root / "wheels", root / "venv"
    copy_sources(sources)
    run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "--wheel-dir",
            str(wheels),
            str(sources),
        ]
    )
    (wheel,) = wheels.glob("cablespan-*.whl")
    # One import name in site-packages: everything the wheel installs is under cablespan/
    # (geometry/ and service/ map to cablespan.geometry and cablespan.service).
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    tops = {name.split("/", 1)[0] for name in names if ".dist-info/" not in name}
    assert tops == {"cablespan"}, tops
    (top_level,) = [n for n in names if n.endswith(".dist-info/top_level.txt")] or [None]
    if top_level is not None:
        with zipfile.ZipFile(wheel) as archive:
            assert archive.read(top_level).decode().split() == ["cablespan"]
    shipped = [n for n in names if n.endswith(".nbi")]
    assert any(n.startswith("cablespan/geometry/spans/__pycache__/") for n in shipped), shipped
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    python = venv / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps"]
    import uvicorn

    run([*pip, str(wheel), f"uvicorn=={uvicorn.__version__}"])
    site = Path(
        run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
        ).stdout.strip()
    )
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    cache, data, workdir = root / "cache", root / "data", root / "srv"
    paths = {IMAGE_VENV: str(venv), IMAGE_CACHE: str(cache), IMAGE_DATA: str(data)}
    env = {}
    for key, value in config["env"].items():
        value = value.replace("${PATH}", "/usr/bin:/bin")
        for image_path, local in paths.items():
            value = value.replace(image_path, local)
        env[key] = value
    env["CABLESPAN_AUTH"] = "off"  # as `docker run -e CABLESPAN_AUTH=off`
    workdir.mkdir()
    # The image build: `cablespan warmup` with NUMBA_CACHE_DIR='', as root, into the venv.
    warm_env = {**env, "NUMBA_CACHE_DIR": ""}
    warm = run([str(venv / "bin" / "cablespan"), "warmup"], env=warm_env, cwd=workdir)
    assert "NOT COMPILED" not in warm.stdout, warm.stdout
    assert str(site / "cablespan" / "geometry" / "spans" / "__pycache__") in warm.stdout
    where = "import cablespan.geometry as g; print(g.__file__)"
    location = run([str(python), "-c", where], env=env, cwd=workdir)
    assert location.stdout.strip() == str(site / "cablespan" / "geometry" / "__init__.py")
    for generic in ("geometry", "service"):  # no generic top-level name is installed
        probe = f"import importlib.util as u; print(u.find_spec({generic!r}))"
        assert run([str(python), "-c", probe], env=env, cwd=workdir).stdout.strip() == "None"
    # The CASPR example ships with the package: found through importlib.resources in
    # the installed site-packages, and `cablespan spans` reads it (its bodies' q_min/q_max
    # as the workspace) from there.
    find = "from importlib import resources as r; print(r.files('cablespan.geometry') / 'data')"
    caspr = Path(run([str(python), "-c", find], env=env, cwd=workdir).stdout.strip()) / "caspr"
    assert caspr == site / "cablespan" / "geometry" / "data" / "caspr"
    assert {"CoGiRo_cables.xml", "CoGiRo_bodies.xml"} <= {p.name for p in caspr.iterdir()}
    argv = ["spans", "--robot", str(caspr / "CoGiRo_cables.xml"), "--method", "sampled"]
    own_cache = {**env, "NUMBA_CACHE_DIR": str(root / "caspr-numba")}  # not the image's
    spans = run([str(venv / "bin" / "cablespan"), *argv, "--samples", "2"], env=own_cache)
    assert "note: workspace from CASPR bodies q_min/q_max" in spans.stdout, spans.stdout
    for directory in (cache / "numba", data):
        directory.mkdir(parents=True)
    if os.geteuid() == 0:
        for directory in (cache, cache / "numba", data):
            os.chown(directory, NOBODY, NOBODY)
    workdir.chmod(0o555)
    run(["chmod", "-R", "a-w", str(venv)])
    port = free_port()
    cmd = list(config["cmd"])
    cmd[cmd.index("--host") + 1] = "127.0.0.1"
    cmd[cmd.index("--port") + 1] = str(port)
    cmd[0] = shutil.which(cmd[0], path=env["PATH"]) or cmd[0]
    assert cmd[0] == str(venv / "bin" / "uvicorn")
    command, who = unprivileged(cmd)
    print(f"image check: server runs as {who}")
    log = root / "server.log"
    with log.open("wb") as out:
        server = subprocess.Popen(
            command, cwd=workdir, env=env, stdout=out, stderr=subprocess.STDOUT
        )
        try:
            exercise(f"http://127.0.0.1:{port}", server, log)
        finally:
            server.send_signal(signal.SIGTERM)
            code = server.wait(timeout=30)
    text = log.read_text(errors="replace")
    # uvicorn re-raises the SIGTERM it handled once its graceful shutdown is complete.
    assert code in (0, -signal.SIGTERM), text
    assert "Application shutdown complete" in text, text
    assert "Traceback" not in text, text
    # The shipped kernels were used: numba's cache in the image's cache directory was
    # seeded from them (not compiled: a compile would have taken seconds per kernel).
    assert list((cache / "numba").rglob("support.support_kernel-*.nbi")), text


def exercise(url: str, server: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + 60
    while True:
        assert server.poll() is None, log.read_text(errors="replace")
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                break
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, log.read_text(errors="replace")
        time.sleep(0.1)
    health = httpx.get(f"{url}/healthz", timeout=5)
    assert health.json()["status"] == "ok"
    spans = httpx.post(f"{url}/v1/spans", json={}, timeout=60)
    assert spans.status_code == 200, spans.text
    body = spans.json()
    assert (body["robot"], body["certified"], len(body["spans"])) == ("CoGiRo", True, 8)
    deadline = time.monotonic() + 60  # the workers may still be starting
    while (ready := httpx.get(f"{url}/readyz", timeout=5)).status_code != 200:
        assert time.monotonic() < deadline, ready.text
        time.sleep(0.2)
    assert ready.json()["database"] == "ok"
