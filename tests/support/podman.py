"""The service's container image, built and run with podman on a machine without a Docker
engine or an image registry (tests/test_image_podman.py; docs/deploy.md).

The base image is bootstrapped from Debian packages: ``debootstrap --variant=minbase
--include=python3,python3-venv bookworm``, a ``python`` link, and the host's CA bundle
(Debian's ca-certificates file) copied in so that pip inside the build trusts the package
index as the host does. Its tarball is kept in ``~/.cache/cablespan`` (or
``$CABLESPAN_CACHE``) and imported once into podman's store as `BASE`; later runs reuse
both. Then ``podman build --format docker --network host --build-arg PYTHON_IMAGE=BASE``
builds the Dockerfile (``--format docker`` keeps its HEALTHCHECK, which the OCI format
drops). Podman reads the containers.conf written by `podman_env`: runc as the runtime,
events to a file, and on cgroup v1 ``cgroup_manager = "cgroupfs"`` and
``default_ulimits = []``. ``make podman`` installs podman, runc and debootstrap (Debian's).

Run as a script, ``python tests/support/podman.py`` builds the image and prints its tag.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CACHE = Path(os.environ.get("CABLESPAN_CACHE") or Path.home() / ".cache" / "cablespan")
BASE = "localhost/cablespan-base:bookworm"
IMAGE = "localhost/cablespan:test"
SUITE = "bookworm"
MIRROR = "http://deb.debian.org/debian"
HOST_CA_BUNDLE = Path("/etc/ssl/certs/ca-certificates.crt")
# Building takes minutes (pip installs the locked dependencies, numba compiles kernels).
BUILD_TIMEOUT_S = 1800
# Untagged images older than this are removed after each build: a build of a changed tree
# leaves the last image untagged and its builder stage behind (about 2.9 GB between them),
# which filled the disk after a dozen builds; the layer cache of the builds within this
# age stays, so a rebuild with unchanged sources still takes seconds.
PRUNE_UNTAGGED_AFTER = "6h"


# Run inside the image: import every compiled extension module of its site-packages (a
# shared object broken by the build's pruning and stripping fails here); prints the count
# and one line per module that failed.
IMPORT_EVERY_EXTENSION = """
import importlib, sysconfig
from pathlib import Path
site = Path(sysconfig.get_paths()["purelib"])
import psycopg  # psycopg_binary's modules refuse to load before it
names = sorted(
    ".".join((*p.relative_to(site).parts[:-1], p.name.split(".")[0]))
    for p in site.rglob("*.cpython-*.so")
    if not any(part.endswith(".libs") for part in p.relative_to(site).parts)
)
print(len(names))
for name in names:
    try:
        importlib.import_module(name)
    except Exception as error:
        print(f"{name}: {type(error).__name__}: {error}")
"""


def cgroup_v1() -> bool:
    """Whether /sys/fs/cgroup is the cgroup v1 hierarchy (v2 mounts cgroup2fs there)."""
    return not Path("/sys/fs/cgroup/cgroup.controllers").exists()


def podman_env() -> dict[str, str]:
    """The environment for podman: ``CONTAINERS_CONF`` names this module's own
    containers.conf (the machine's /etc/containers is left alone)."""
    conf = CACHE / "podman" / "containers.conf"
    lines = ["[containers]"]
    if cgroup_v1():
        lines.append("default_ulimits = []")
    lines += ["", "[engine]", 'runtime = "runc"', 'events_logger = "file"']
    if cgroup_v1():
        lines.append('cgroup_manager = "cgroupfs"')
    text = "\n".join(lines) + "\n"
    conf.parent.mkdir(parents=True, exist_ok=True)
    if not conf.exists() or conf.read_text() != text:
        conf.write_text(text)
    return {**os.environ, "CONTAINERS_CONF": str(conf)}


def podman(*args: str, check: bool = True, timeout: float = 120, **kwargs):
    """``podman --runtime runc ARGS`` with `podman_env`; output captured as text."""
    command = ["podman", "--runtime", "runc", *args]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=timeout, env=podman_env(), **kwargs
    )
    if check and result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{result.stdout}\n{result.stderr}")
    return result


def unusable_reason() -> str | None:
    """Why podman cannot run containers on this machine, or None when it can."""
    if shutil.which("podman") is None:
        return "podman is not installed (`make podman` installs Debian's)"
    if shutil.which("runc") is None:
        return "runc is not installed (`make podman` installs Debian's)"
    try:
        info = podman("info", check=False, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"podman info failed: {error}"
    if info.returncode != 0:
        return f"podman info failed: {info.stderr.strip()[-500:]}"
    return None


def base_tarball() -> Path:
    """The bootstrapped base's tarball in the cache, made with debootstrap when missing."""
    tarball = CACHE / f"base-{SUITE}.tar"
    if tarball.exists():
        return tarball
    if shutil.which("debootstrap") is None:
        raise RuntimeError("debootstrap is not installed (`make podman` installs Debian's)")
    CACHE.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cablespan-base-", dir=CACHE) as work:
        root = Path(work) / "root"
        include = "--include=python3,python3-venv"
        command = ["debootstrap", "--variant=minbase", include, SUITE, str(root), MIRROR]
        result = subprocess.run(command, capture_output=True, text=True, timeout=1800)
        if result.returncode != 0:
            raise RuntimeError(f"debootstrap failed:\n{result.stdout[-3000:]}\n{result.stderr}")
        (root / "usr/bin/python").symlink_to("python3")
        certs = root / "etc/ssl/certs"
        certs.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(HOST_CA_BUNDLE, certs / "ca-certificates.crt")
        # What the image does not need: apt's package lists and caches, the docs.
        for junk in ("var/lib/apt/lists", "var/cache/apt", "usr/share/doc", "usr/share/man"):
            shutil.rmtree(root / junk, ignore_errors=True)
        partial = Path(work) / "base.tar"
        subprocess.run(["tar", "-C", str(root), "-cf", str(partial), "."], check=True)
        partial.replace(tarball)
    return tarball


def ensure_base() -> str:
    """`BASE` in podman's store (imported from `base_tarball` when missing)."""
    if podman("image", "exists", BASE, check=False).returncode == 0:
        return BASE
    ca = "/etc/ssl/certs/ca-certificates.crt"
    changes = [f"ENV SSL_CERT_FILE={ca}", f"ENV PIP_CERT={ca}", 'CMD ["python3"]']
    flags = [arg for change in changes for arg in ("--change", change)]
    podman("import", *flags, str(base_tarball()), BASE, timeout=600)
    return BASE


def build(tag: str = IMAGE, context: Path = REPO) -> str:
    """Build the Dockerfile of `context` on `ensure_base`; returns `tag`. Podman's layer
    cache makes a rebuild with unchanged sources take seconds; then the untagged images
    older than `PRUNE_UNTAGGED_AFTER` go."""
    base = ensure_base()
    podman(
        "build",
        "--format",
        "docker",
        "--network",
        "host",
        "--build-arg",
        f"PYTHON_IMAGE={base}",
        "--tag",
        tag,
        str(context),
        timeout=BUILD_TIMEOUT_S,
    )
    # untagged images of builds older than PRUNE_UNTAGGED_AFTER (never a tagged one)
    podman("image", "prune", "--force", "--filter", f"until={PRUNE_UNTAGGED_AFTER}", check=False)
    return tag


def image_size_bytes(tag: str = IMAGE) -> int:
    return int(podman("image", "inspect", "--format", "{{.Size}}", tag).stdout.strip())


if __name__ == "__main__":
    reason = unusable_reason()
    if reason:
        sys.exit(f"podman cannot run here: {reason}")
    print(build())
    print(f"size: {image_size_bytes() / 1e6:.0f} MB")
