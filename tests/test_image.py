"""The container image: hadolint, the lock file, the Dockerfile's runtime stage, and the
real image built and run with podman (tests/support/podman.py).

The podman tests (marked slow and service) build the Dockerfile on a base bootstrapped
from Debian packages (cached in ~/.cache/cablespan and in podman's store; podman's layer
cache makes a rebuild with unchanged sources take seconds), then run it: ready within a
bound, uid 10001, a read-only site-packages, JSON logs, a remote exact verification
through the command-line client, the HEALTHCHECK command, SIGTERM, the data volume across
a restart, and two containers on one PostgreSQL. They skip only when podman cannot run
on the machine at all (not installed, or ``podman info`` fails); ``make test`` installs
it (``make podman``). The containers share the host's network (``--network host``:
PostgreSQL of tests/support/postgres.py listens on 127.0.0.1), each on its own port
through ``UVICORN_PORT``.
"""

from __future__ import annotations

import json
import re
import secrets
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from support import podman
from support.documents import stabilizer
from support.live_server import free_port
from support.metrics import until

REPO = Path(__file__).resolve().parents[1]
DOCKERFILE = REPO / "Dockerfile"
LOCK = REPO / "requirements.lock"
IMAGE_VENV = "/opt/cablespan"
IMAGE_DATA = "/data"
IMAGE_UID = 10001
# Generous bounds (a loaded machine): a state reached, not a speed measured.
READY_WITHIN_S = 180
STOP_WITHIN_S = 10
CLI = Path(sys.executable).parent / "cablespan"
# Extension modules that do not load when imported on their own, in any install.
EXTENSIONS_NOT_LOADED_ALONE = {
    # numba's optional threading layers: TBB and the system's libgomp are not in the
    # image (numba runs its own workqueue layer)
    "numba.np.ufunc.tbbpool",
    "numba.np.ufunc.omppool",
    "scipy.linalg._matfuncs_sqrtm_triu",  # a circular import, unless through scipy.linalg
    "PIL._imagingtk",  # Tk: no tkinter in a server image
    "matplotlib.backends._tkagg",
}
slow_service = [pytest.mark.slow, pytest.mark.service]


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


def stages() -> list[list[tuple[str, str]]]:
    """(instruction, arguments) of each stage (FROM included), continuations joined."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    lines = [
        ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")
    ]
    found: list[list[tuple[str, str]]] = []
    for line in lines:
        word, _, rest = line.partition(" ")
        if word.upper() == "FROM":
            found.append([])
        if found:
            found[-1].append((word.upper(), rest.strip()))
    return found


def image_config() -> dict:
    env: dict[str, str] = {}
    config: dict = {"env": env}
    for word, rest in stages()[-1]:
        if word == "ENV":
            for pair in shlex.split(rest):
                key, _, value = pair.partition("=")
                env[key] = value
        elif word in ("CMD", "VOLUME"):
            config[word.lower()] = json.loads(rest)
        elif word in ("USER", "WORKDIR"):
            config[word.lower()] = rest
        elif word == "HEALTHCHECK":
            config["healthcheck"] = rest
    return config


def test_the_image_runs_as_a_numeric_non_root_user_with_exec_form_cmd() -> None:
    config = image_config()
    uid, _, gid = config["user"].partition(":")
    assert uid.isdigit() and int(uid) == IMAGE_UID and gid.isdigit()
    assert config["cmd"][:2] == ["uvicorn", "cablespan.service.app:app"]
    assert "--timeout-graceful-shutdown" in config["cmd"]
    assert config["volume"] == [IMAGE_DATA]
    assert config["env"]["CABLESPAN_DATA_DIR"] == IMAGE_DATA
    assert config["env"]["PATH"].startswith(f"{IMAGE_VENV}/bin:")
    # JSON logs from uvicorn's own loggers too: its --log-config, written at build time.
    cmd = config["cmd"]
    assert cmd[cmd.index("--log-config") + 1] == f"{IMAGE_VENV}/logging.json"
    assert "/readyz" in config["healthcheck"] and "/healthz" not in config["healthcheck"]


def test_the_base_is_pinned_by_digest_and_the_runtime_copies_only_the_venv() -> None:
    text = DOCKERFILE.read_text()
    (default,) = re.findall(r"^ARG PYTHON_IMAGE=(\S+)$", text[: text.index("\nFROM ")], re.M)
    assert re.fullmatch(r"python:3\.11-slim-bookworm@sha256:[0-9a-f]{64}", default), default
    froms = [stage[0][1] for stage in stages()]
    assert froms == ["${PYTHON_IMAGE} AS builder", "${PYTHON_IMAGE}"]
    # The runtime stage gets the finished venv and nothing else: no lock file, no wheel,
    # no sources (each COPY is a layer that a later `rm` does not shrink).
    copies = [rest for word, rest in stages()[-1] if word in ("COPY", "ADD")]
    assert copies == [f"--from=builder {IMAGE_VENV} {IMAGE_VENV}"]


# ---------------------------------------------------------------- the real image


class Container:
    """One container of the image on the host's network, on its own port."""

    def __init__(self, image: str, env: dict[str, str], volume: str | None = None) -> None:
        self.name = f"cablespan-test-{secrets.token_hex(4)}"
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        args = ["run", "--detach", "--name", self.name, "--network", "host"]
        for key, value in {"UVICORN_PORT": str(self.port), **env}.items():
            args += ["--env", f"{key}={value}"]
        if volume is not None:
            args += ["--volume", f"{volume}:{IMAGE_DATA}"]
        self.started = time.monotonic()
        podman.podman(*args, image)

    def start(self) -> None:
        self.started = time.monotonic()
        podman.podman("start", self.name)

    def running(self) -> bool:
        state = podman.podman("inspect", "--format", "{{.State.Running}}", self.name)
        return state.stdout.strip() == "true"

    def wait_ready(self) -> float:
        """Seconds from start to the first 200 of /readyz (fails after READY_WITHIN_S)."""

        def ready() -> bool:
            assert self.running(), self.logs()
            try:
                return httpx.get(f"{self.url}/readyz", timeout=5).status_code == 200
            except httpx.TransportError:
                return False

        assert until(ready, READY_WITHIN_S), self.logs()
        return time.monotonic() - self.started

    def exec(self, *command: str, check: bool = True) -> subprocess.CompletedProcess:
        return podman.podman("exec", self.name, *command, check=check)

    def logs(self) -> str:
        result = podman.podman("logs", self.name, check=False)
        return result.stdout + result.stderr

    def stop(self) -> tuple[float, int]:
        """``podman stop`` (SIGTERM, SIGKILL after 30 s): (seconds, exit code)."""
        started = time.monotonic()
        podman.podman("stop", "--time", "30", self.name, timeout=60)
        seconds = time.monotonic() - started
        code = podman.podman("inspect", "--format", "{{.State.ExitCode}}", self.name)
        return seconds, int(code.stdout.strip())

    def remove(self) -> None:
        # --volumes: the anonymous volume of /data too, when no named one was mounted
        podman.podman("rm", "--force", "--volumes", "--time", "2", self.name, check=False)


@pytest.fixture(scope="module")
def image() -> Iterator[str]:
    reason = podman.unusable_reason()
    if reason is not None:
        pytest.skip(f"podman cannot run containers on this machine: {reason}")
    started = time.monotonic()
    tag = podman.build()
    size_mb = podman.image_size_bytes(tag) / 1e6
    print(f"image {tag}: built in {time.monotonic() - started:.0f} s, {size_mb:.0f} MB")
    yield tag


@pytest.fixture
def volume() -> Iterator[str]:
    name = f"cablespan-test-{secrets.token_hex(4)}"
    podman.podman("volume", "create", name)
    yield name
    podman.podman("volume", "rm", "--force", name, check=False)


def verify_remotely(url: str, key: str) -> subprocess.CompletedProcess:
    """``cablespan verify --server URL --mode exact`` of the stabilizer, from this venv."""
    command = [str(CLI), "verify", "--server", url, "--api-key", key, "--mode", "exact"]
    command += ["--fail-on", "collision"]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
@pytest.mark.service
def test_the_image_serves_verifies_keeps_its_data_and_stops_on_sigterm(
    image: str, volume: str
) -> None:
    container = Container(image, {"CABLESPAN_WORKERS": "2"}, volume=volume)
    try:
        ready_s = container.wait_ready()
        print(f"/readyz answered 200 after {ready_s:.1f} s")
        assert httpx.get(f"{container.url}/readyz").json()["database"] == "ok"
        # The user, and a site-packages it cannot write.
        assert container.exec("id", "-u").stdout.strip() == str(IMAGE_UID)
        probe = (
            "import pathlib, cablespan\n"
            "site = pathlib.Path(cablespan.__file__).parents[1]\n"
            "try:\n"
            "    (site / 'probe').write_text('x')\n"
            "except PermissionError:\n"
            "    print('read-only', site)\n"
        )
        where = container.exec("python", "-c", probe).stdout.split()
        assert where[0] == "read-only" and where[1].startswith(f"{IMAGE_VENV}/lib/"), where
        # Nothing that only building or testing uses: no pip, setuptools, wheel, Cython,
        # pytest; no lock file, no wheels, no sources.
        absent = (
            "import importlib.util as u, sys; "
            "sys.exit(sum(u.find_spec(m) is not None for m in sys.argv[1:]))"
        )
        gone = ("pip", "setuptools", "wheel", "Cython", "pytest", "hypothesis")
        assert container.exec("python", "-c", absent, *gone, check=False).returncode == 0
        # One import name in site-packages, and the package's data files shipped with it
        # (the CASPR example, read through importlib.resources).
        layout = (
            "import importlib.util as u, json\n"
            "from importlib import resources\n"
            "print([u.find_spec(n) is None for n in ('geometry', 'service')])\n"
            "caspr = resources.files('cablespan.geometry') / 'data' / 'caspr'\n"
            "print(json.dumps(sorted(p.name for p in caspr.iterdir())))\n"
        )
        generic, caspr = container.exec("python", "-c", layout).stdout.splitlines()
        assert generic == "[True, True]"
        assert {"CoGiRo_cables.xml", "CoGiRo_bodies.xml"} <= set(json.loads(caspr)), caspr
        # Every compiled extension module loads (none broken by the pruning or `strip`),
        # but numba's optional threading layers, the Tk modules and one scipy module that
        # only loads through its package.
        output = container.exec("python", "-c", podman.IMPORT_EVERY_EXTENSION).stdout
        count, *failures = output.splitlines()
        assert int(count) > 200, output
        failed = {line.split(":")[0] for line in failures}
        assert failed <= EXTENSIONS_NOT_LOADED_ALONE, failures
        leftovers = ["/src", "/wheels", "/opt/build", "/tmp/requirements.lock"]
        found = container.exec("ls", "-d", *leftovers, check=False)
        assert found.stdout == "", found.stdout
        # A key for a tenant, then a remote exact verification through the client.
        made = container.exec("cablespan", "keys", "create", "--tenant", "image")
        key = made.stdout.strip().splitlines()[-1]
        tenant_id = re.search(r"^tenant image \((\S+)\)", made.stdout, re.M)[1]
        remote = verify_remotely(container.url, key)
        assert remote.returncode == 1, remote.stdout + remote.stderr  # the collision gate
        assert "verdicts: 1 collision, 23 clear, 0 undecided" in remote.stdout, remote.stdout
        headers = {"Authorization": f"Bearer {key}"}
        stored = httpx.get(f"{container.url}/v1/verifications", headers=headers).json()
        ids = [item["id"] for item in stored["items"]]
        assert len(ids) == 1, stored
        # The HEALTHCHECK, run by podman as the engine would (kept by --format docker).
        inspected = podman.podman("image", "inspect", "--format", "{{json .HealthCheck}}", image)
        health = json.loads(inspected.stdout)
        assert health["Test"][:2] == ["CMD", "python"], health
        assert "/readyz" in health["Test"][-1], health
        assert podman.podman("healthcheck", "run", container.name).returncode == 0
        # ... and the command does tell: pointed at a port where nothing listens, it fails.
        wrong = podman.podman(
            "exec", "--env", "UVICORN_PORT=1", container.name, *health["Test"][1:], check=False
        )
        assert wrong.returncode != 0
        # Every log line is one JSON object, uvicorn's own included; the access lines
        # name the tenant.
        lines = [json.loads(line) for line in container.logs().splitlines() if line.strip()]
        loggers = {entry["logger"] for entry in lines}
        assert {"uvicorn.error", "cablespan.access"} <= loggers, loggers
        started = [e for e in lines if e["message"].startswith("Started server process")]
        assert started and started[0]["logger"] == "uvicorn.error"
        verifications = [
            e for e in lines if e.get("path") == "/v1/verifications" and e["method"] == "POST"
        ]
        assert verifications and {e["tenant"] for e in verifications} == {tenant_id}
        # SIGTERM: a graceful stop, well before podman's SIGKILL.
        seconds, code = container.stop()
        print(f"stopped on SIGTERM in {seconds:.1f} s, exit code {code}")
        assert seconds < STOP_WITHIN_S
        assert code in (0, 128 + 15), container.logs()
        assert "Application shutdown complete" in container.logs()
        # The data volume outlives the container's stop: the key and the stored
        # verification are there after a restart.
        container.start()
        container.wait_ready()
        again = httpx.get(f"{container.url}/v1/verifications", headers=headers)
        assert again.status_code == 200, again.text
        assert [item["id"] for item in again.json()["items"]] == ids
    finally:
        container.remove()


@pytest.mark.slow
@pytest.mark.service
def test_two_containers_of_the_image_share_one_postgresql(image: str, postgres) -> None:
    database = postgres.new_database()
    env = {"CABLESPAN_WORKERS": "1", "CABLESPAN_DATABASE_URL": database}
    first, second = Container(image, env), Container(image, env)
    try:
        first.wait_ready()
        second.wait_ready()
        assert httpx.get(f"{first.url}/readyz").json()["database"] == "ok"
        # A key made in one container authenticates on the other: one database.
        made = first.exec("cablespan", "keys", "create", "--tenant", "shared")
        headers = {"Authorization": f"Bearer {made.stdout.strip().splitlines()[-1]}"}
        created = httpx.post(
            f"{first.url}/v1/devices", json=stabilizer(), headers=headers, timeout=60
        )
        assert created.status_code == 201, created.text
        device_id = created.json()["id"]
        seen = httpx.get(f"{second.url}/v1/devices/{device_id}", headers=headers)
        assert seen.status_code == 200, seen.text
        assert seen.json()["id"] == device_id
        listed = httpx.get(f"{second.url}/v1/devices", headers=headers).json()
        assert [item["id"] for item in listed["items"]] == [device_id]
    finally:
        first.remove()
        second.remove()
        postgres.drop_database(database)
