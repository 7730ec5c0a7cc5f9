"""The examples of README.md and docs/*.md run as written.

Every ``$ `` line of a ```` ```console ```` block and every ```` ```python ```` block of
every page runs (how the blocks are read: tests/support/doc_examples.py), in the page's order,
in a scratch directory of its own that holds every ```` ```json file=NAME ```` block of
the documentation and links to the repository's ``tests/data`` and ``examples``: from a
clone's root, with those files saved there, the examples run as written.
``cablespan`` is the virtualenv's console script; ``http://127.0.0.1:8000`` is replaced
by the URL of a live uvicorn server (local mode, without keys). A command must exit 0
and print the lines shown after it; a Python block must exit 0.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support.doc_examples import DOCUMENTED_URL, PAGES, REPO, Example, examples, files, unmatched

EXAMPLES = [example for page in PAGES for example in examples(page)]

# What a page of each kind must show at least, run here (a page that loses its
# examples fails, rather than passing with nothing to run).
LEAST = {
    "README.md": {"console": 2, "python": 1},
    "docs/quickstart.md": {"console": 3, "python": 2},
    "docs/cli.md": {"console": 20},
    "docs/api.md": {"console": 20, "python": 7},
}


def test_the_documentation_has_runnable_examples() -> None:
    counts: dict[str, dict[str, int]] = {}
    for example in EXAMPLES:
        kinds = counts.setdefault(example.page, {})
        kinds[example.kind] = kinds.get(example.kind, 0) + 1
    for page, least in LEAST.items():
        for kind, n in least.items():
            assert counts.get(page, {}).get(kind, 0) >= n, (page, kind, counts.get(page))
    # Both interfaces, and the remote command line, are exercised.
    commands = [e.code for e in EXAMPLES if e.kind == "console"]
    assert sum(c.startswith("cablespan ") for c in commands) >= 20
    assert sum(DOCUMENTED_URL in c for c in commands) >= 20
    assert any(f"--server {DOCUMENTED_URL}" in c for c in commands)
    python = [e.code for e in EXAMPLES if e.kind == "python"]
    assert sum(DOCUMENTED_URL in code for code in python) >= 5
    assert len(EXAMPLES) >= 55, len(EXAMPLES)  # 52 before the README moved to docs/


def test_every_file_the_examples_read_is_defined() -> None:
    """A bare ``NAME.json`` in an example is a ```json file=NAME``` block of the
    documentation, or written by that command or an earlier one of the same page."""
    defined = files()
    assert {"robot.json", "workspace.json", "bad_workspace.json", "device.json"} <= set(defined)
    for k, example in enumerate(EXAMPLES):
        for name in re.findall(r"(?<![\w/.-])[\w-]+\.json\b", example.code):
            written = any(
                e.page == example.page and e.kind == "console" and f"> {name}" in e.code
                for e in EXAMPLES[: k + 1]
            )
            assert name in defined or written, (
                f"{example.where} reads {name}, which no ```json file= block defines"
            )


_SCRATCH: dict[str, Path] = {}


@pytest.fixture
def scratch(example: Example, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One directory per page, shared by its examples in order (a command may read what
    an earlier one of the same page wrote)."""
    if example.page not in _SCRATCH:
        root = tmp_path_factory.mktemp(re.sub(r"\W", "_", example.page))
        for name, (text, _) in files().items():
            (root / name).write_text(text, encoding="utf-8")
        (root / "tests").mkdir()
        (root / "tests" / "data").symlink_to(REPO / "tests" / "data")
        (root / "examples").symlink_to(REPO / "examples")
        _SCRATCH[example.page] = root
    return _SCRATCH[example.page]


# A page's examples share its scratch directory and run in order: under pytest-xdist
# one worker runs them all (tests/README.md).
@pytest.mark.parametrize(
    "example",
    [
        pytest.param(e, id=e.where, marks=pytest.mark.xdist_group(f"docs-examples:{e.page}"))
        for e in EXAMPLES
    ],
)
def test_docs_example(example: Example, scratch: Path, live_server: str) -> None:
    if re.search(r"\bjq\b", example.code) and shutil.which("jq") is None:
        pytest.skip("jq is not installed")
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    code = example.code.replace(DOCUMENTED_URL, live_server)
    if example.kind == "python":
        argv = [sys.executable, "-c", code]
    else:
        argv = ["bash", "-o", "pipefail", "-c", code]
    done = subprocess.run(
        argv,
        cwd=scratch,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"{example.where}:\n{example.code}\n{done.stdout}"
    missing = unmatched(example.expected, done.stdout)
    assert missing is None, (
        f"{example.where}: {example.code}\nexpected (in order): {missing}\noutput:\n{done.stdout}"
    )
