"""The README is the front page: what cablespan is, how to install it, the two commands
of a fresh clone, one example of the command line, of Python and of HTTP, and links to
docs/ for the rest, in at most 300 lines.

Its examples run with those of docs/*.md (tests/test_docs_examples.py); here, what the
README must hold and that its claims about the Makefile and CI are true.
"""

from __future__ import annotations

import re

from support.doc_examples import DOCUMENTED_URL, README, REPO, blocks, examples

MAX_LINES = 300
SECTIONS = [
    "## Install",
    "## Two commands",
    "## The command line",
    "## From Python",
    "## Over HTTP",
    "## Design studies",
    "## Configuration and limits",
    "## Documentation",
]


def readme_lines() -> list[str]:
    return README.read_text(encoding="utf-8").splitlines()


def section(heading: str) -> str:
    """The text of one ``## `` section, without its heading."""
    lines = readme_lines()
    start = lines.index(heading) + 1
    end = next((k for k in range(start, len(lines)) if lines[k].startswith("## ")), len(lines))
    return "\n".join(lines[start:end])


def test_readme_is_at_most_300_lines() -> None:
    assert len(readme_lines()) <= MAX_LINES, len(readme_lines())


def test_readme_has_its_sections_in_order() -> None:
    headings = [line for line in readme_lines() if line.startswith("## ")]
    assert headings == SECTIONS


def test_readme_says_how_to_install_with_pip_and_from_a_clone() -> None:
    install = section("## Install")
    shown = [b.text for b in blocks(README) if b.kind == "sh"]
    assert any(re.search(r"^pip install \.", text, re.M) for text in shown), shown
    assert any(re.search(r"^make \.venv/\.installed", text, re.M) for text in shown), shown
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^\$\(STAMP\): pyproject\.toml$", makefile, re.M)  # STAMP = .venv/.installed
    assert "STAMP := $(VENV)/.installed" in makefile and "VENV := .venv" in makefile
    assert "make wheel" in install and re.search(r"^wheel: ", makefile, re.M)


def test_readme_has_one_example_of_each_interface() -> None:
    """One command line, one Python and one HTTP example, each executed by
    tests/test_docs_examples.py."""
    run = examples(README)
    cli = [e for e in run if e.kind == "console" and e.code.startswith("cablespan ")]
    http = [e for e in run if e.kind == "console" and DOCUMENTED_URL in e.code]
    python = [e for e in run if e.kind == "python"]
    assert cli and http and python
    assert all(e.expected for e in cli + http), "a README command shows its output"
    assert any(re.search(r"^import cablespan$", e.code, re.M) for e in python)
    assert all("assert " in e.code for e in python), "the Python example checks its claims"


def test_readme_defines_its_files_before_using_them() -> None:
    """The first mention of each document file says what it is: its paragraph links to
    the section of docs/formats.md that defines it."""
    text = README.read_text(encoding="utf-8")
    paragraphs = re.split(r"\n\s*\n", text)
    for name, anchor in (
        ("robot.json", "robot"),
        ("workspace.json", "workspace"),
        ("device.json", "device"),
    ):
        first = next(p for p in paragraphs if name in p)
        assert f"(docs/formats.md#{anchor})" in first, (name, first)


def test_readme_links_to_every_main_document() -> None:
    docs = section("## Documentation")
    for page in ("README", "quickstart", "concepts", "cli", "formats", "api", "deploy"):
        assert f"(docs/{page}.md)" in docs, page
    for page in ("configuration", "performance", "how-it-works", "limits", "math"):
        assert f"(docs/{page}.md)" in docs, page


def test_the_two_commands_are_what_ci_and_the_demo_test_run() -> None:
    """The README's two fresh-clone commands, as written, are the Makefile targets that
    CI runs (`.ci/run` is `make test`, on a fresh clone) and that tests/test_demo.py
    runs (`make run` is examples/demo.py after setting up .venv)."""
    two = next(b for b in blocks(README) if b.kind == "console")
    assert [line.split("#")[0].strip() for line in two.lines] == ["make run", "make test"]
    assert two.text in section("## Two commands") + "\n"
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^run: \$\(STAMP\)\n\t\$\(BIN\)/python examples/demo\.py$", makefile, re.M)
    # `make test` lints, installs what the suite's real components need (chromium,
    # PostgreSQL, podman), then runs every test.
    test = r"^test: lint \$\(CHROMIUM\)(?: [a-z]+)*\n\t\$\(BIN\)/python -m pytest \$\(XDIST\)$"
    assert re.search(test, makefile, re.M)
    # on two pytest-xdist workers (tests/README.md)
    assert re.search(r"^XDIST \?= -n 2 --dist loadgroup$", makefile, re.M)
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert ci[-1] == "make test"
