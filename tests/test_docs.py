"""The documentation travels with the repository.

A clone holds everything its README, docs and code comments point at: nothing points
outside the repository, every ``docs/math.md §N`` citation names a section that exists,
and every relative link in README.md and docs/*.md resolves to a file of the clone.
"""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Built from pieces so that this file does not match itself.
OUTSIDE = ("../" + "shared", "/work/" + "shared", "MATH" + ".md")


def tracked_text_files() -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    suffixes = {".py", ".md", ".toml", ".json", ".txt", ".cfg", ".yml", ".yaml", ".html"}
    names = {"Makefile", "Dockerfile", "run"}
    return [
        ROOT / p
        for p in out
        if (Path(p).suffix in suffixes or Path(p).name in names) and (ROOT / p).is_file()
    ]


def test_nothing_points_outside_the_repository() -> None:
    offenders = []
    for path in tracked_text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for needle in OUTSIDE:
            if needle in text:
                offenders.append(f"{path.relative_to(ROOT)}: {needle}")
    assert offenders == []


def math_sections() -> set[int]:
    text = (ROOT / "docs" / "math.md").read_text(encoding="utf-8")
    return {int(m) for m in re.findall(r"^## (\d+)\. ", text, flags=re.MULTILINE)}


def test_math_sections_are_numbered_from_one_without_gaps() -> None:
    sections = math_sections()
    assert sections == set(range(1, max(sections) + 1)) and len(sections) >= 8


def test_every_math_citation_names_an_existing_section() -> None:
    sections = math_sections()
    cited: dict[int, list[str]] = {}
    pattern = re.compile(r"docs/math\.md §(\d+)(?:[–-](\d+))?")
    for path in tracked_text_files():
        for m in pattern.finditer(path.read_text(encoding="utf-8", errors="replace")):
            lo = int(m.group(1))
            hi = int(m.group(2) or lo)
            for s in range(lo, hi + 1):
                cited.setdefault(s, []).append(str(path.relative_to(ROOT)))
    assert cited, "the code cites docs/math.md"
    assert {s: where for s, where in cited.items() if s not in sections} == {}


def test_relative_links_resolve() -> None:
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    broken = []
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in link.findall(md.read_text(encoding="utf-8")):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (md.parent / target).exists():
                broken.append(f"{md.relative_to(ROOT)} -> {target}")
    assert broken == []
