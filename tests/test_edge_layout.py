"""The edge's shape: one-directional imports, no cycles, the HTTP side never imports
the CLI; every error the app returns is problem+json with the request id."""

from __future__ import annotations

import ast
import subprocess
import sys
import warnings
from pathlib import Path

from cablespan.service.http.app import create_app
from cablespan.service.settings import Settings, default_settings

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient

REPO = Path(__file__).resolve().parents[1]


def _module_name(path: Path) -> str:
    """The installed name of a source file: geometry/ and service/ install as
    cablespan.geometry and cablespan.service (pyproject.toml's package-dir)."""
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    if parts[0] != "cablespan":
        parts.insert(0, "cablespan")
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    """Module -> the first-party modules it imports (anywhere in its body)."""
    modules = {
        _module_name(p): p
        for root in ("service", "geometry", "cablespan")
        for p in (REPO / root).rglob("*.py")
    }
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            deps |= {t for t in targets if t in modules and t != name}
        graph[name] = deps
    return graph


def test_import_graph_has_no_cycles():
    graph = _imports()
    assert "cablespan.service.cli" in graph and "cablespan.service.http.app" in graph
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            # `import a.b` also runs a/__init__; a package importing its own
            # submodules is not a cycle through that edge.
            if node.startswith(dep + "."):
                continue
            if state.get(dep) == 1:
                cycles.append([*stack[stack.index(dep) :], dep])
            elif dep not in state:
                visit(dep, [*stack, dep])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []


def test_http_side_and_core_never_import_the_cli_or_the_edge():
    graph = _imports()
    for module, deps in graph.items():
        if module.startswith("cablespan.service.http") or not module.startswith(
            "cablespan.service.cli"
        ):
            assert not any(
                d == "cablespan.service.cli" or d.startswith("cablespan.service.cli.") for d in deps
            ), module
        if module.startswith("cablespan.geometry"):
            assert not any(d.startswith("cablespan.service") for d in deps), module


FRAMEWORKS = ("fastapi", "starlette")
# What only a server runs: the typed client must work without any of it.
SERVER_SIDE = (
    "cablespan.service.documents",
    "cablespan.service.usecases",
    "cablespan.service.executor",
    "cablespan.service.store",
)
CLIENT_SIDE = ("cablespan.client", "cablespan.loaders", "cablespan.documents_io")


def _sources() -> dict[str, ast.Module]:
    return {
        _module_name(path): ast.parse(path.read_text(encoding="utf-8"))
        for root in ("service", "geometry", "cablespan")
        for path in (REPO / root).rglob("*.py")
    }


def _framework_imports() -> dict[str, set[str]]:
    """Module -> the web frameworks it imports itself, anywhere in its body (a lazy
    import inside a function or under TYPE_CHECKING counts)."""
    out: dict[str, set[str]] = {}
    for module, tree in _sources().items():
        found: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            else:
                continue
            found |= {n.split(".")[0] for n in names if n.split(".")[0] in FRAMEWORKS}
        out[module] = found
    return out


def _reached(
    graph: dict[str, set[str]], module: str, skip: frozenset[str] = frozenset()
) -> dict[str, list[str]]:
    """Every first-party module that loading `module` may load -> one import path to
    it (importing ``a.b.c`` also runs ``a.b``); modules in `skip` are not followed."""
    paths = {module: [module]}
    todo = [module]
    while todo:
        node = todo.pop()
        deps = set(graph.get(node, ()))
        parts = node.split(".")
        deps |= {".".join(parts[:k]) for k in range(1, len(parts))} & graph.keys()
        for dep in sorted(deps - paths.keys() - skip):
            paths[dep] = [*paths[node], dep]
            todo.append(dep)
    return paths


def _is_http_side(module: str) -> bool:
    """service/http/, and service/app.py: the ASGI entry point of uvicorn (``app =
    create_app()``), nothing else."""
    return module in ("cablespan.service.http", "cablespan.service.app") or module.startswith(
        "cablespan.service.http."
    )


def test_only_the_http_side_imports_the_web_framework():
    """The runtime layer (jobs, executor, tasks, use cases, store, documents, designs,
    limiter, problems, report, CLI...), the core and the client import neither FastAPI
    nor Starlette, not even lazily or through a first-party module."""
    graph = _imports()
    direct = _framework_imports()
    assert direct["cablespan.service.http.app"] == {"fastapi", "starlette"}  # the test sees them
    for module in ("jobs", "limiter", "problems", "executor", "tasks", "usecases"):
        assert f"cablespan.service.{module}" in graph, module
    assert direct["cablespan.service.http.auth"] == {"fastapi"}  # auth is HTTP now
    offenders = []
    for module in sorted(graph):
        if _is_http_side(module):
            continue
        for dep, path in _reached(graph, module).items():
            if direct.get(dep):
                offenders.append(f"{' -> '.join(path)} imports {sorted(direct[dep])}")
    assert offenders == []


def test_the_typed_client_loads_no_server_side_module():
    """`cablespan.client` and `cablespan.loaders` (and the readers they share with the
    service, `cablespan.documents_io`) reach neither the web framework nor any module of
    `cablespan.service`; the core reaches neither the service nor the client. The root
    package ``cablespan`` names its exports lazily (under TYPE_CHECKING and in
    ``__getattr__``), so it is not followed here: the subprocess below checks what
    importing and using the client really loads."""
    graph = _imports()
    direct = _framework_imports()
    root = frozenset({"cablespan"})
    for module in CLIENT_SIDE:
        assert module in graph, module
        for dep, path in _reached(graph, module, root).items():
            assert not dep.startswith("cablespan.service"), " -> ".join(path)
            assert not direct.get(dep), " -> ".join(path)
    for module in (m for m in graph if m.startswith("cablespan.geometry")):
        for dep, path in _reached(graph, module, root).items():
            assert dep.startswith("cablespan.geometry"), " -> ".join(path)
    code = (
        "import sys\n"
        "import cablespan.client as c, cablespan.loaders as l\n"
        "doc = c.device_document()\n"
        "assert doc['links'][0]['mesh']['data_base64']\n"
        "assert l.stabilizer().device.name == doc['name']\n"
        "print(sorted(m for m in sys.modules if m.startswith(('cablespan.service', "
        "'fastapi', 'starlette'))))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, check=True, capture_output=True, text=True
    )
    assert out.stdout.strip() == "[]"
    for name in SERVER_SIDE:  # the names the test guards exist
        assert name in graph, name


def test_no_private_name_crosses_a_module():
    """No module of service/ or cablespan/ imports another module's private name
    (``from m import _x``, or a private module ``m._x``): they use public seams."""
    offenders = []
    for module, tree in _sources().items():
        if module.startswith("cablespan.geometry"):
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [f"{node.module}.{alias.name}" for alias in node.names]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                if not name.startswith("cablespan."):
                    continue
                if any(p.startswith("_") and not p.startswith("__") for p in name.split(".")):
                    offenders.append(f"{module} imports {name}")
    assert offenders == []


def test_importing_the_app_loads_no_cli_module():
    code = (
        "import sys, cablespan.service.app\n"
        "cli = 'cablespan.service.cli'\n"
        "bad = [m for m in sys.modules if m == cli or m.startswith(cli + '.')]\n"
        "print(bad)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, check=True, capture_output=True, text=True
    )
    assert out.stdout.strip() == "[]"


def test_framework_errors_are_problem_json_with_the_request_id():
    client = TestClient(create_app(Settings()))
    missing = client.get("/v1/nothing", headers={"X-Request-ID": "abc-123"})
    assert missing.status_code == 404
    assert missing.headers["content-type"] == "application/problem+json"
    assert missing.headers["x-request-id"] == "abc-123"
    assert missing.json() == {
        "type": "https://cablespan.dev/problems/not-found",
        "title": "Not found",
        "status": 404,
        "detail": "Not Found",
        "instance": "/v1/nothing",
        "request_id": "abc-123",
    }
    wrong = client.get("/v1/spans")
    assert wrong.status_code == 405
    assert wrong.json()["type"].endswith("/method-not-allowed")
    assert wrong.headers["allow"] == "POST"
    generated = wrong.headers["x-request-id"]
    assert len(generated) == 32 and wrong.json()["request_id"] == generated
    # An unusable client id (too long / control characters) is replaced.
    long_id = client.get("/healthz", headers={"X-Request-ID": "x" * 200})
    assert long_id.headers["x-request-id"] != "x" * 200


def test_invalid_input_is_problem_json_naming_the_field():
    client = TestClient(create_app(Settings(auth="off")))
    r = client.post(
        "/v1/spans",
        json={"workspace": {"position": 3, "orientation": {"min": [0, 0, 0], "max": [0, 0, 0]}}},
    )
    assert r.status_code == 422
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"] == "https://cablespan.dev/problems/invalid-input"
    assert body["detail"].startswith("workspace.position: ")
    assert body["errors"][0]["loc"] == ["body", "workspace", "position"]
    assert body["instance"] == "/v1/spans"


def test_body_cap_applies_to_spans_as_well():
    client = TestClient(create_app(Settings(max_body_bytes=100)))
    json_headers = {"content-type": "application/json"}
    r = client.post("/v1/spans", content=b"{}" + b" " * 99, headers=json_headers)
    assert r.status_code == 413
    assert r.json()["detail"] == "request body exceeds the size cap of 100 bytes"
    # Exactly at the cap: the empty object padded with whitespace (whitespace alone is
    # no JSON text, a 422).
    ok = client.post("/v1/spans", content=b"{}" + b" " * 98, headers=json_headers)
    assert ok.status_code == 200


def test_docs_page_uses_only_local_assets_and_they_are_served():
    import re

    client = TestClient(create_app(Settings()))
    page = client.get("/docs")
    assert page.status_code == 200 and "SwaggerUIBundle" in page.text
    refs = re.findall(r'(?:src|href)="([^"]+)"', page.text) + re.findall(
        r"url: '([^']+)'", page.text
    )
    assert len(refs) >= 4, refs
    for ref in refs:
        assert ref.startswith("/") and not ref.startswith("//"), ref  # this server only
        asset = client.get(ref)
        assert asset.status_code == 200 and len(asset.content) > 500, ref
    js = client.get("/docs/assets/swagger-ui-bundle.js").text
    assert "SwaggerUIBundle" in js
    # Swagger UI 5 reads the OpenAPI 3.1 document FastAPI publishes.
    assert client.get("/openapi.json").json()["openapi"].startswith("3.1")


def test_settings_read_the_environment(monkeypatch):
    monkeypatch.setenv("CABLESPAN_MAX_SAMPLES", "7")
    monkeypatch.setenv("CABLESPAN_AUTH", "off")
    monkeypatch.setenv("CABLESPAN_DATA_DIR", "/tmp/cablespan-test")
    settings = Settings()
    assert settings.max_samples == 7 and settings.auth == "off"
    assert str(settings.data_dir) == "/tmp/cablespan-test"
    assert default_settings().max_samples == 15  # the published defaults ignore it
    doc = TestClient(create_app(settings)).get("/openapi.json").json()
    assert doc["components"]["schemas"]["SpansRequest"]["properties"]["samples"]["maximum"] == 7


def test_published_examples_are_accepted():
    client = TestClient(create_app(Settings()))
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for name, path in (("SpansRequest", "/v1/spans"), ("VerifyRequest", "/v1/verify")):
        examples = schemas[name]["examples"]
        assert examples
        for example in examples:
            r = client.post(path, json=example)
            assert r.status_code == 200, (name, r.text)
    operations = client.get("/openapi.json").json()["paths"]
    ids = {op["operationId"] for methods in operations.values() for op in methods.values()}
    assert {"getHealth", "createSpans", "verify"} <= ids


def test_the_wheel_lists_every_package_of_the_tree():
    """pyproject's explicit package list names every folder with an ``__init__.py``
    under cablespan/, geometry/ and service/ (installed as cablespan.geometry and
    cablespan.service): a package left out installs nothing and breaks the wheel's
    imports, which only the slow image test would notice."""
    import tomllib

    listed = set(
        tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    names = {
        "cablespan": "cablespan",
        "geometry": "cablespan.geometry",
        "service": "cablespan.service",
    }
    found = set()
    for top, dotted in names.items():
        for init in (REPO / top).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / top).parts
            found.add(".".join((dotted, *rel)))
    assert found - listed == set(), "add these to pyproject.toml's packages"
