"""The documentation travels with the repository, and says each thing in one place.

A clone holds everything its README, docs and code comments point at: nothing points
outside the repository, every ``docs/math.md §N`` citation names a section that exists,
every relative link in README.md, docs/*.md and benchmarks/README.md resolves to a file
of the clone and, with a ``#fragment``, to a heading of it; docs/README.md lists every
page of docs/. One place each: the settings table (docs/configuration.md, generated),
the benchmark figures (docs/performance.md), each example file (one ```json file=```
block, linked from every page that uses it before it is used).
"""

import os
import re
import subprocess
from pathlib import Path

from support.doc_examples import PAGES, blocks, files

ROOT = Path(__file__).resolve().parents[1]
LINKED = [*PAGES, ROOT / "benchmarks" / "README.md"]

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


def prose(path: Path) -> list[tuple[int, str]]:
    """(line number, text) of the lines of a page outside its fenced blocks."""
    out, inside = [], False
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if text.startswith("```"):
            inside = not inside
        elif not inside:
            out.append((number, text))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for _, text in prose(path):
        m = re.match(r"^#{1,6} (.+)$", text)
        if m:
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def test_slugs_are_githubs() -> None:
    assert slug("Span mode: CoGiRo × the 3-arm stabilizer") == (
        "span-mode-cogiro--the-3-arm-stabilizer"
    )
    assert slug("Spans: `cablespan spans`") == "spans-cablespan-spans"
    assert slug("Health, metrics and logs") == "health-metrics-and-logs"


def test_relative_links_resolve() -> None:
    link = re.compile(r"\]\(([^)#\s]*)(?:#([^)\s]*))?\)")
    broken = []
    for md in LINKED:
        for number, text in prose(md):
            for target, fragment in link.findall(text):
                if "://" in target or target.startswith("mailto:"):
                    continue
                where = f"{md.relative_to(ROOT)}:{number} -> {target}#{fragment}"
                path = (md.parent / target) if target else md
                exists = path.exists()
                if exists and fragment:
                    exists = path.suffix == ".md" and fragment in anchors(path)
                if not exists:
                    broken.append(where)
    assert broken == []


def test_the_docs_index_lists_every_page() -> None:
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    listed = set(re.findall(r"\]\(([\w-]+\.md)\)", index))
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} - {"README.md"}
    assert listed == pages


def test_every_setting_is_documented_with_its_default() -> None:
    """docs/configuration.md holds the table that ``python -m cablespan.service.settings``
    prints, and so every setting."""
    from cablespan.service.settings import Settings, markdown_table

    doc = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    start = doc.index("<!-- settings table:")
    block = doc[doc.index("\n", start) + 1 : doc.index("<!-- end of settings table -->")]
    assert block.strip() == markdown_table(), "docs/configuration.md settings table is stale"
    for name in Settings.model_fields:
        assert f"`CABLESPAN_{name.upper()}`" in block
    for md in PAGES:
        if md.name != "configuration.md":
            assert "<!-- settings table" not in md.read_text(encoding="utf-8"), md


# A benchmark figure: a duration, a rate or a speed-up ("51.7 ms", "12.9 M", "1.81×"), or
# the target one is held to.
FIGURE = re.compile(
    r"\d[\d,.]*(\s*(ms|µs|s|min|M|k|million|points/s|requests/s)(?!\w)|×)|\b[Tt]arget\b"
)


def test_benchmark_figures_live_in_docs_performance() -> None:
    """benchmarks/README.md says how to run each benchmark and links to
    docs/performance.md for its figures; neither it nor README.md quotes one (the
    output shown in an example is not a benchmark figure)."""
    bench = ROOT / "benchmarks" / "README.md"
    for md in (bench, ROOT / "README.md"):
        quoted = [f"{n}: {t}" for n, t in prose(md) if FIGURE.search(t)]
        assert quoted == [], md
        assert "performance.md" in md.read_text(encoding="utf-8"), md
    scripts = {p.name for p in (ROOT / "benchmarks").glob("bench_*.py")}
    text = bench.read_text(encoding="utf-8")
    assert {s for s in scripts if f"## `{s}`" not in text} == set()
    assert re.findall(r"\| [^|]+ \|", text) == []  # no table of results


def test_each_example_file_is_introduced_before_it_is_used() -> None:
    """A page using an example file (``robot.json``, ...) says what it is at its first
    mention: that paragraph links to the page whose block defines the file or, on that
    page, is the paragraph just before the block."""
    for name, (_, where) in files().items():
        home = ROOT / where.rsplit(":", 1)[0]
        mention = re.compile(rf"(?<![\w/.-]){re.escape(name)}\b")
        for md in PAGES:
            paragraphs = re.split(r"\n\s*\n", md.read_text(encoding="utf-8"))
            first = next((k for k, p in enumerate(paragraphs) if mention.search(p)), None)
            if first is None:
                continue
            page = md.relative_to(ROOT)
            if md == home:
                after = paragraphs[first + 1] if first + 1 < len(paragraphs) else ""
                assert after.startswith(f"```json file={name}\n"), (str(page), name)
            else:
                link = Path(os.path.relpath(home, md.parent)).as_posix()
                assert re.search(rf"\]\({re.escape(link)}(#[^)]*)?\)", paragraphs[first]), (
                    f"{page}: the first mention of {name} does not link to {link}:\n"
                    f"{paragraphs[first]}"
                )


def test_examples_import_the_one_installed_name() -> None:
    """The wheel installs only ``cablespan``: no example imports ``geometry`` or
    ``service`` as top-level packages, in code or in a command."""
    wrong = re.compile(
        r"^\s*(from|import)\s+(geometry|service)\b|python -m (geometry|service)\b"
        r"|uvicorn (geometry|service)\."
    )
    found = [
        f"{b.page}:{b.line + k}: {line}"
        for md in [*LINKED, ROOT / "docs" / "README.md"]
        for b in blocks(md)
        for k, line in enumerate(b.lines)
        if wrong.search(line)
    ]
    assert found == []
    for md in LINKED:
        for n, t in prose(md):
            assert not re.search(r"`(from|import) (geometry|service)\b", t), f"{md}:{n}: {t}"


def test_the_deploy_page_quotes_the_images_command_exactly() -> None:
    """docs/deploy.md shows the Dockerfile's CMD, word for word."""
    quoted = [list(b.lines) for md in PAGES for b in blocks(md) if b.kind == "dockerfile"]
    dockerfile = (ROOT / "Dockerfile").read_text(encoding="utf-8")
    cmd = [line for line in dockerfile.splitlines() if line.startswith("CMD ")]
    assert len(cmd) == 1 and quoted == [cmd]
    assert any(b.kind == "dockerfile" for b in blocks(ROOT / "docs" / "deploy.md"))
    for claim in ("USER 10001:10001", 'VOLUME ["/data"]', "CABLESPAN_DATA_DIR=/data"):
        assert claim in dockerfile, claim
