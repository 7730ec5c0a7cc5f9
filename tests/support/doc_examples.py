"""The fenced blocks of the documentation, read once for the documentation tests.

A page is README.md or one of docs/*.md. Its fenced blocks are read by their info
string:

- ```` ```console ````: every line starting with ``$ `` is a command, run with bash;
  the non-blank lines after it, up to the next command, are output it must print, in
  order (``...`` alone stands for lines left out, ``...`` inside a line for any text,
  durations such as ``47 ms`` are ignored). Lines of a console block before its first
  ``$ `` (``make run  # ...``) are not run: they are described, and checked, by the
  README's tests.
- ```` ```python ````: run in a fresh interpreter; the block asserts what it claims.
- ```` ```json file=NAME ````: the file ``NAME`` that the examples read. Each name is
  defined by exactly one page, which says what it is before any page uses it.

Every other block (```` ```sh ````, ```` ```text ````, ...) is shown, not run.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
PAGES = [README, *sorted((REPO / "docs").glob("*.md"))]
DOCUMENTED_URL = "http://127.0.0.1:8000"
FENCE = re.compile(r"^```(.*)$")
DURATION = re.compile(r"\b\d+(\.\d+)? ms\b")


@dataclass(frozen=True)
class Block:
    """One fenced block: its info string, its lines, the line number of its first line."""

    page: str
    info: str
    lines: tuple[str, ...]
    line: int

    @property
    def kind(self) -> str:
        return self.info.split()[0] if self.info.split() else ""

    @property
    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


@dataclass
class Example:
    """One executed example: a console command (and the output shown) or a Python block."""

    page: str
    line: int
    kind: str  # "console" | "python"
    code: str
    expected: list[str] = field(default_factory=list)

    @property
    def where(self) -> str:
        return f"{self.page}:{self.line}"


def page_name(path: Path) -> str:
    return str(path.relative_to(REPO))


def blocks(path: Path) -> list[Block]:
    """Every fenced block of one page, in order."""
    out, info, body, start = [], None, [], 0
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        fence = FENCE.match(text)
        if fence and info is None:
            info, body, start = fence.group(1).strip(), [], number + 1
        elif fence:
            out.append(Block(page_name(path), info, tuple(body), start))
            info = None
        elif info is not None:
            body.append(text)
    assert info is None, f"{page_name(path)} has an unclosed code fence"
    return out


def examples(path: Path) -> list[Example]:
    """The executed examples of one page, in the order they run."""
    out: list[Example] = []
    for block in blocks(path):
        if block.kind == "python":
            out.append(Example(block.page, block.line, "python", block.text))
        elif block.kind == "console":
            current: Example | None = None
            for offset, text in enumerate(block.lines):
                if text.startswith("$ "):
                    current = Example(block.page, block.line + offset, "console", text[2:])
                    out.append(current)
                elif current is not None and text.strip():
                    current.expected.append(text)
    return out


def files() -> dict[str, tuple[str, str]]:
    """name -> (text, page defining it) of every ```` ```json file=NAME ```` block."""
    out: dict[str, tuple[str, str]] = {}
    for path in PAGES:
        for block in blocks(path):
            for word in block.info.split()[1:]:
                if word.startswith("file="):
                    name = word.removeprefix("file=")
                    assert name not in out, (
                        f"{name} is defined twice: {out[name][1]} and {block.page}:{block.line}"
                    )
                    out[name] = (block.text, f"{block.page}:{block.line}")
    return out


def normalise(text: str) -> str:
    return " ".join(DURATION.sub("<duration>", text).split())


def unmatched(expected: list[str], output: str) -> str | None:
    """The first expected line missing from ``output`` (in order), or None."""
    actual = [normalise(line) for line in output.splitlines()]
    position = 0
    for line in expected:
        if line.strip() == "...":
            continue
        want = normalise(line)
        pattern = ".*".join(re.escape(part) for part in want.split("..."))
        found = next(
            (
                k
                for k in range(position, len(actual))
                if actual[k] == want or re.fullmatch(pattern, actual[k])
            ),
            None,
        )
        if found is None:
            return line
        position = found + 1
    return None
