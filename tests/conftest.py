"""Test configuration and the fixtures shared by several test modules.

* One deterministic hypothesis profile for the whole suite.
* The service in local mode (``CABLESPAN_AUTH=off``, a temporary data directory) for
  every app built from the environment; tests of keys and tenants set their own.
* Shared helpers (pure functions, constants, the live-server and browser drivers) live
  in the package ``tests/support/`` and import as ``support.<module>``: pytest puts
  ``tests/`` on ``sys.path`` (the default ``prepend`` import mode, ``tests/`` having no
  ``__init__.py``). No test module imports another (tests/test_suite_layout.py).
* Shared fixtures below, computed once per session: CoGiRo with its default workspace
  and its spans, the shipped stabilizer (as a device and as the exact-mode scene),
  the thin wedge of tests/support/thin_wedge.py, an in-process client of the app and
  a real uvicorn server. Their values are read, never modified, by the tests.
* Markers (``slow``, ``service``, ``browser``) are registered in pyproject.toml; see
  tests/README.md for the fast inner loop.
"""

from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

_DATA_DIR = tempfile.mkdtemp(prefix="cablespan-test-data-")
atexit.register(shutil.rmtree, _DATA_DIR, ignore_errors=True)
os.environ.setdefault("CABLESPAN_AUTH", "off")
os.environ.setdefault("CABLESPAN_DATA_DIR", _DATA_DIR)

settings.register_profile("cablespan", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("cablespan")

REPO = Path(__file__).resolve().parents[1]


def load_example(name: str):
    """The module examples/<name>.py (registered in sys.modules under its name)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "examples" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def cogiro_scene():
    """(robot, workspace): CoGiRo and its default workspace (geometry/data/cogiro.json)."""
    from support.scenes import cogiro

    return cogiro()


@pytest.fixture(scope="session")
def cogiro_spans(cogiro_scene):
    """CoGiRo's certified spans over its default workspace (the 8 cables)."""
    from cablespan.geometry.spans.span_set import compute_spans

    return compute_spans(*cogiro_scene)


@pytest.fixture(scope="session")
def stabilizer_device():
    """The shipped stabilizer (examples/stabilizer.py) as a Device, shipped tessellation."""
    return load_example("stabilizer").stabilizer_device()


@pytest.fixture(scope="session")
def stabilizer(cogiro_scene, cogiro_spans, stabilizer_device):
    """(robot, workspace, spans, sweep): the stabilizer on CoGiRo, exact mode's scene."""
    from cablespan.geometry.model.sweep import JointSweep

    robot, ws = cogiro_scene
    return robot, ws, cogiro_spans, JointSweep(stabilizer_device)


@pytest.fixture(scope="session")
def thin_wedge():
    """The spans of tests/support/thin_wedge.py's one cable over ±2° of yaw."""
    from support.thin_wedge import thin_wedge_spans

    return thin_wedge_spans()


@pytest.fixture(scope="session")
def client():
    """An in-process client of the app built from the environment (local mode)."""
    from cablespan.service.app import app
    from fastapi.testclient import TestClient

    return TestClient(app)


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Base URL of a real uvicorn server running the app, e.g. http://127.0.0.1:41234,
    for local use: authentication off, a temporary data directory."""
    from support.live_server import LiveServer

    data_dir = tmp_path_factory.mktemp("live-server-data")
    with LiveServer(env={"CABLESPAN_AUTH": "off", "CABLESPAN_DATA_DIR": str(data_dir)}) as url:
        yield url


@pytest.fixture(scope="session")
def postgres() -> Iterator[object]:
    """A real PostgreSQL server for the session (tests/support/postgres.py): initdb and
    pg_ctl in a temporary directory, on a free loopback port; ``postgres.new_database()``
    is the URL of a new empty database."""
    from support.postgres import PostgresServer

    with PostgresServer() as server:
        yield server


def _module_wide_fixture(item: pytest.Item) -> bool:
    """Whether `item` uses a module- or class-scoped fixture defined in its own module
    (a cluster, servers, a built image, a scene): such a module is one xdist group."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    own = item.nodeid.split("::", 1)[0]
    for defs in info.name2fixturedefs.values():
        for fixturedef in defs:
            if fixturedef.scope in ("module", "class") and fixturedef.baseid.startswith(own):
                return True
    return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A test that uses the real uvicorn server (`live_server`) is a service test.

    Under pytest-xdist's ``--dist loadgroup`` (``make test``), the tests of a module
    whose tests share a module- or class-scoped fixture form one group, run by one
    worker, so that the fixture is set up once; every other test is handed out alone to
    whichever worker is free (tests/README.md)."""
    for item in items:
        if {"live_server", "postgres"} & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.service)
        if config.pluginmanager.hasplugin("xdist") and _module_wide_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
