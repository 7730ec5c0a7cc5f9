"""README.md's fenced blocks: the files its examples write, and its output normalised
(durations vary)."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


README = REPO / "README.md"


DOCUMENTED_URL = "http://127.0.0.1:8000"


FENCE = re.compile(r"^```(.*)$")


DURATION = re.compile(r"\b\d+(\.\d+)? ms\b")


def readme_blocks() -> list[tuple[str, list[str], int]]:
    """(info string, lines, line number of the first line) of every fenced block."""
    blocks, info, body, start = [], None, [], 0
    for number, text in enumerate(README.read_text(encoding="utf-8").splitlines(), 1):
        fence = FENCE.match(text)
        if fence and info is None:
            info, body, start = fence.group(1).strip(), [], number + 1
        elif fence:
            blocks.append((info, body, start))
            info = None
        elif info is not None:
            body.append(text)
    assert info is None, "README.md has an unclosed code fence"
    return blocks


def readme_files() -> dict[str, str]:
    files = {}
    for info, body, _ in readme_blocks():
        words = info.split()
        for word in words[1:]:
            if word.startswith("file="):
                files[word.removeprefix("file=")] = "\n".join(body) + "\n"
    return files


def normalise(text: str) -> str:
    return " ".join(DURATION.sub("<duration>", text).split())
