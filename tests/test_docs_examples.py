"""The examples of docs/*.md run as written.

As for the README (tests/test_readme.py): every ``$ `` line of a ```` ```console ````
block runs with bash in a scratch directory holding the README's ``file=`` blocks
(robot.json, workspace.json, bad_workspace.json), and the lines shown after it must
appear in its output, in order (``...`` stands for lines left out). Every
```` ```python ```` block runs in a fresh interpreter in the same directory and must
exit 0 (the blocks assert what they claim). ``http://127.0.0.1:8000`` is the URL of a
live uvicorn server.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from support.readme import DOCUMENTED_URL, FENCE, normalise, readme_files

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted((REPO / "docs").glob("*.md"))


@dataclass
class Snippet:
    doc: str
    line: int
    kind: str  # "console" | "python"
    code: str
    expected: list[str] = field(default_factory=list)


def snippets() -> list[Snippet]:
    out: list[Snippet] = []
    for doc in DOCS:
        info, body, start = None, [], 0
        for number, text in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            fence = FENCE.match(text)
            if fence and info is None:
                info, body, start = fence.group(1).strip(), [], number + 1
                continue
            if fence:
                kind = info.split()[:1]
                if kind == ["python"]:
                    out.append(Snippet(doc.name, start, "python", "\n".join(body) + "\n"))
                elif kind == ["console"]:
                    for offset, line in enumerate(body):
                        if line.startswith("$ "):
                            out.append(Snippet(doc.name, start + offset, "console", line[2:]))
                        elif (
                            out
                            and out[-1].kind == "console"
                            and out[-1].line >= start
                            and line.strip()
                        ):
                            out[-1].expected.append(line)
                info = None
                continue
            if info is not None:
                body.append(text)
        assert info is None, f"{doc.name} has an unclosed code fence"
    return out


SNIPPETS = snippets()


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("docs")
    for name, text in readme_files().items():
        (root / name).write_text(text, encoding="utf-8")
    return root


def test_the_docs_have_runnable_examples() -> None:
    docs = {s.doc for s in SNIPPETS}
    assert {"api.md", "quickstart.md"} <= docs
    api = [s for s in SNIPPETS if s.doc == "api.md"]
    assert sum(s.kind == "python" for s in api) >= 3
    assert sum(s.kind == "console" and "curl" in s.code for s in api) >= 3


@pytest.mark.parametrize("snippet", SNIPPETS, ids=[f"{s.doc}:{s.line}" for s in SNIPPETS])
def test_docs_example(snippet: Snippet, scratch: Path, live_server: str) -> None:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(REPO)
    code = snippet.code.replace(DOCUMENTED_URL, live_server)
    if snippet.kind == "python":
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
    where = f"{snippet.doc} line {snippet.line}"
    assert done.returncode == 0, f"{where}:\n{snippet.code}\n{done.stdout}"
    actual = [normalise(line) for line in done.stdout.splitlines()]
    position = 0
    for expected in snippet.expected:
        if expected.strip() == "...":
            continue
        want = normalise(expected)
        matches = [
            k
            for k in range(position, len(actual))
            if actual[k] == want or re.fullmatch(_pattern(want), actual[k])
        ]
        assert matches, f"{where}: {snippet.code}\nexpected (in order): {expected}\n{done.stdout}"
        position = matches[0] + 1


def _pattern(want: str) -> str:
    """An expected line whose ``...`` stands for any text (e.g. ``verdicts: 18 clear ...``)."""
    return ".*".join(re.escape(part) for part in want.split("..."))
