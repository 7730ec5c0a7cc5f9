"""The test suite's own layout, read with `ast`: test modules import shared helpers from
tests/support/ and shared fixtures come from tests/conftest.py, never from another
test module; helpers live in tests/support/, not beside the tests; every marker a test
uses is registered (pyproject.toml, with --strict-markers)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
TEST_MODULES = sorted(TESTS.glob("test_*.py"))
SUPPORT_MODULES = sorted((TESTS / "support").glob("*.py"))


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file, at any depth (functions too)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def is_test_module(name: str) -> bool:
    parts = name.split(".")
    return parts[-1].startswith("test_") or parts[:1] == ["conftest"] or "conftest" in parts


def test_the_suite_has_its_test_modules_and_support_package():
    assert len(TEST_MODULES) > 50
    assert (TESTS / "support" / "__init__.py").is_file()
    assert {p.stem for p in SUPPORT_MODULES} >= {"oracle", "live_server", "scenes"}


@pytest.mark.parametrize("path", TEST_MODULES + SUPPORT_MODULES, ids=lambda p: p.name)
def test_no_module_imports_a_test_module_or_conftest(path: Path):
    wrong = [(line, name) for line, name in imported_modules(path) if is_test_module(name)]
    assert wrong == [], f"{path.name} imports test modules: {wrong}"


def test_the_check_sees_every_kind_of_import_of_a_test_module(tmp_path: Path):
    sample = tmp_path / "sample.py"
    sample.write_text(
        "import test_a\nfrom test_b import x\nfrom tests.test_c import y\n"
        "def f():\n    from test_d import z\n"
        "import conftest\nfrom support.oracle import w\nimport pytest\n",
        encoding="utf-8",
    )
    names = [name for _, name in imported_modules(sample) if is_test_module(name)]
    assert sorted(names) == ["conftest", "test_a", "test_b", "test_d", "tests.test_c"]


def test_helpers_live_in_support_not_beside_the_tests():
    loose = sorted(
        p.name
        for p in TESTS.glob("*.py")
        if p.name != "conftest.py" and not p.name.startswith("test_")
    )
    assert loose == []


def test_no_test_module_imports_a_name_only_for_its_side_effect():
    """A fixture imported from elsewhere is a name the module never uses (hence the
    `noqa: F401` it needed); shared fixtures belong in conftest.py."""
    for path in TEST_MODULES:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in tree.body:
            if isinstance(node, ast.ImportFrom):
                line = path.read_text(encoding="utf-8").splitlines()[node.lineno - 1]
                assert "F401" not in line, f"{path.name}:{node.lineno}: {line}"


def used_markers(path: Path) -> set[str]:
    """Names X of every `pytest.mark.X` in the file (decorators and `pytestmark`)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Attribute)
            and node.value.attr == "mark"
            and isinstance(node.value.value, ast.Name)
            and node.value.value.id == "pytest"
        ):
            names.add(node.attr)
    return names


BUILT_IN_MARKS = {"parametrize", "skip", "skipif", "xfail", "usefixtures", "filterwarnings"}


def test_the_speed_markers_are_registered_and_every_used_marker_is(pytestconfig):
    assert pytestconfig.option.strict_markers  # an unregistered marker is an error
    registered = {line.split(":")[0].strip() for line in pytestconfig.getini("markers")}
    assert {"slow", "service", "browser"} <= registered
    used = set().union(*(used_markers(p) for p in TEST_MODULES))
    assert {"slow", "service", "browser"} <= used
    assert used - BUILT_IN_MARKS <= registered


@pytest.mark.parametrize("path", TEST_MODULES + SUPPORT_MODULES, ids=lambda p: p.name)
def test_helpers_are_imported_from_the_support_package(path: Path):
    """`from oracle import ...` would find nothing once the helper moved (or, worse, an
    unrelated installed module of that name): helpers import as `support.<module>`."""
    helpers = {p.stem for p in SUPPORT_MODULES} - {"__init__"}
    wrong = [(line, name) for line, name in imported_modules(path) if name in helpers]
    assert wrong == [], f"{path.name} imports helpers by a bare name: {wrong}"
