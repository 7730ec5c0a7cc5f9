"""README examples run as written.

Every line starting with ``$ `` in a ```` ```console ```` block is run with bash, in
order, in one scratch directory that holds the README's ```` ```json file=NAME ````
blocks and a link to the repository's ``tests/data`` (for the CASPR example).
``cablespan`` is the virtualenv's console script; ``http://127.0.0.1:8000`` is replaced
by the URL of a live uvicorn server. Each command must exit 0, and the output lines the
README shows after it must appear in its output (stdout and stderr), in order, with
whitespace collapsed and durations (``47 ms``) ignored; ``...`` stands for lines left
out. Every ```` ```python ```` block runs in a fresh interpreter in the same directory,
against the same server, and must exit 0 (the blocks assert what they claim). The
```` ```dockerfile ```` block is the Dockerfile's own ``CMD`` line.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from support.readme import DOCUMENTED_URL, README, normalise, readme_blocks, readme_files

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Example:
    command: str
    expected: list[str] = field(default_factory=list)
    line: int = 0


def readme_examples() -> list[Example]:
    examples: list[Example] = []
    for info, body, start in readme_blocks():
        if info.split()[:1] != ["console"]:
            continue
        for offset, text in enumerate(body):
            if text.startswith("$ "):
                examples.append(Example(text[2:], line=start + offset))
            elif examples and examples[-1].line >= start and text.strip():
                examples[-1].expected.append(text)
    return examples


EXAMPLES = readme_examples()
PYTHON_BLOCKS = [(body, start) for info, body, start in readme_blocks() if info == "python"]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("readme")
    for name, text in readme_files().items():
        (root / name).write_text(text, encoding="utf-8")
    (root / "tests").mkdir()
    (root / "tests" / "data").symlink_to(REPO / "tests" / "data")
    (root / "examples").symlink_to(REPO / "examples")
    return root


def test_readme_has_runnable_examples_of_both_interfaces():
    commands = [e.command for e in EXAMPLES]
    assert sum(c.startswith("cablespan ") for c in commands) >= 5
    assert sum(DOCUMENTED_URL in c for c in commands) >= 4
    assert sum(DOCUMENTED_URL in "\n".join(body) for body, _ in PYTHON_BLOCKS) >= 2
    assert any("--server http://127.0.0.1:8000" in c for c in commands)
    assert {"robot.json", "workspace.json", "bad_workspace.json"} <= set(readme_files())
    for heading in ("## Benchmarks", "## How it works", "## Two commands"):
        assert heading in README.read_text(encoding="utf-8").splitlines()


@pytest.mark.parametrize("example", EXAMPLES, ids=[f"line{e.line}" for e in EXAMPLES])
def test_readme_command(example: Example, scratch: Path, live_server: str):
    if re.search(r"\bjq\b", example.command) and shutil.which("jq") is None:
        pytest.skip("jq is not installed")
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    done = subprocess.run(
        ["bash", "-o", "pipefail", "-c", example.command.replace(DOCUMENTED_URL, live_server)],
        cwd=scratch,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, f"README line {example.line}: {example.command}\n{done.stdout}"
    actual = [normalise(line) for line in done.stdout.splitlines()]
    position = 0
    for expected in example.expected:
        if expected.strip() == "...":
            continue
        want = normalise(expected)
        assert want in actual[position:], (
            f"README line {example.line}: {example.command}\n"
            f"expected line not in output (in order):\n{expected}\noutput:\n{done.stdout}"
        )
        position = actual.index(want, position) + 1


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(REPO)
    return env


@pytest.mark.parametrize(
    ("code", "line"), PYTHON_BLOCKS, ids=[f"python{line}" for _, line in PYTHON_BLOCKS]
)
def test_readme_python_example(code: list[str], line: int, scratch: Path, live_server: str):
    source = "\n".join(code).replace(DOCUMENTED_URL, live_server) + "\n"
    done = subprocess.run(
        [sys.executable, "-c", source],
        cwd=scratch,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"README line {line}:\n{source}\n{done.stdout}"


def test_readme_quotes_the_images_command_exactly():
    """The README's container section shows the Dockerfile's CMD, word for word."""
    quoted = [body for info, body, _ in readme_blocks() if info == "dockerfile"]
    cmd = [
        line
        for line in (REPO / "Dockerfile").read_text(encoding="utf-8").splitlines()
        if line.startswith("CMD ")
    ]
    assert len(cmd) == 1 and quoted == [cmd]
    for claim in ("USER 10001:10001", 'VOLUME ["/data"]', "CABLESPAN_DATA_DIR=/data"):
        assert claim in (REPO / "Dockerfile").read_text(encoding="utf-8"), claim


def test_the_two_commands_are_what_ci_and_the_demo_test_run():
    """The README's two fresh-clone commands, as written, are the Makefile targets that
    CI runs (`.ci/run` is `make test`, on a fresh clone) and that tests/test_demo.py
    runs (`make run` is examples/demo.py after setting up .venv)."""
    two = next(body for info, body, start in readme_blocks() if info == "console")
    assert [line.split("#")[0].strip() for line in two] == ["make run", "make test"]
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^run: \$\(STAMP\)\n\t\$\(BIN\)/python examples/demo\.py$", makefile, re.M)
    assert re.search(r"^test: lint \$\(CHROMIUM\)\n\t\$\(BIN\)/python -m pytest$", makefile, re.M)
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert ci[-1] == "make test"
