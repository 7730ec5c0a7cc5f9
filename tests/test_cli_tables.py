"""The command line's result tables, drawn by rich: aligned columns with the JSON's
values, no escape code when stdout is not a terminal, never wrapped.

`cablespan verify` (span and exact mode, admissible ranges) and `cablespan spans` print
one table each; every row is checked against the ``--json`` report of the same run
parameters, and every column starts where its header does.
"""

from __future__ import annotations

import json
import math

import pytest
from cablespan.service.cli import main
from cablespan.service.cli.console import table, table_text
from cablespan.service.cli.tables import admissible_table

SAMPLED = ["--method", "sampled", "--samples", "3"]
ESC = "\x1b"


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def columns_of(header: str, names: list[str]) -> list[int]:
    """Where each header name starts in the header line."""
    starts, at = [], 0
    for name in names:
        at = header.index(name, at)
        starts.append(at)
        at += len(name)
    return starts


def test_exact_table_rows_are_the_json_aligned_under_their_headers(capsys):
    code, out, err = run(["verify", "--mode", "exact", "--json"], capsys)
    report = json.loads(out)
    code, out, err = run(["verify", "--mode", "exact"], capsys)
    assert code == 0 and err == "" and ESC not in out
    title, header, *rest = out.splitlines()
    rows = rest[: len(report["results"])]
    assert title.startswith("robot CoGiRo, 8 cables; device cogiro-stabilizer, 3 links; exact")
    names = ["cable", "link", "span", "exact", "lower mm", "upper mm", "margin mm", "nodes"]
    starts = columns_of(header, [*names, "witness pose"])
    ends = [s + len(n) for s, n in zip(starts, names, strict=False)]
    for row, r in zip(rows, report["results"], strict=True):
        # Left-aligned columns start under their header, numbers end under theirs.
        assert row[starts[0] :].split()[0] == r["cable"]
        assert row[starts[1] :].split()[0] == r["link"]
        assert row[starts[3] :].split()[0] == r["verdict"]
        for k, key in ((4, "lower_m"), (5, "upper_m"), (6, "margin_m")):
            cell = row[: ends[k]].split()[-1]
            assert float(cell) == pytest.approx(r[key] * 1e3, abs=5e-4)
        assert int(row[: ends[7]].split()[-1]) == r["nodes"]
        pose = row[starts[8] :]
        assert pose.startswith("p=(") and ")° " in pose  # one line, never wrapped
        for name, value in r["witness"]["config"].items():
            degrees = f"{math.degrees(value):.2f}".replace("-0.00", "0.00")
            assert f"{name}={degrees}°" in pose
    collisions = [r for r in rows if " collision " in r]
    assert len(collisions) == 1 and collisions[0].split()[:2] == ["8", "arm_z"]


def test_span_mode_table_rows_are_the_json(capsys):
    code, out, _ = run(["verify", *SAMPLED, "--json"], capsys)
    report = json.loads(out)
    code, out, err = run(["verify", *SAMPLED], capsys)
    assert code == 0 and err == "" and ESC not in out
    lines = out.splitlines()
    words = ["cable", "link", "verdict", "lower", "mm", "upper", "mm", "margin", "mm"]
    assert lines[1].split() == [*words, "witness", "nodes"]
    rows = lines[2 : 2 + len(report["results"])]
    for row, r in zip(rows, report["results"], strict=True):
        cable, link, verdict = row.split()[:3]
        assert (cable, link, verdict) == (r["cable"], r["link"], r["verdict"])
        assert int(row.split()[-1]) == r["nodes"]
    assert lines[2 + len(rows)].startswith("verdicts: 0 clear, ")  # sampled: uncertified


def test_admissible_table_has_a_row_per_range():
    """The table of the JSON's admissible ranges: degrees for a revolute joint,
    millimetres for a prismatic one, the cables a collision range hits."""
    rng = lambda lo, hi, status, cables=(): {  # noqa: E731
        "lower_m": lo, "upper_m": hi, "lower_deg": math.degrees(lo),
        "upper_deg": math.degrees(hi), "status": status, "cables": list(cables),
    }  # fmt: skip
    items = [
        {"link": "boom", "joint": "turn", "kind": "revolute", "ranges": [
            rng(-math.pi, -0.5, "clear"), rng(-0.5, 0.25, "collision", ["front-left", "b"]),
        ]},
        {"link": "slide", "joint": "lift", "kind": "prismatic", "ranges": [
            rng(0.0, 0.0125, "undecided"),
        ]},
    ]  # fmt: skip
    title, tab = admissible_table(items)
    assert title.startswith("admissible joint ranges")
    assert table_text(tab).splitlines() == [
        "link   joint  status         from        to  cables",
        "boom   turn   clear      -180.00°   -28.65°",
        "boom   turn   collision   -28.65°    14.32°  front-left, b",
        "slide  lift   undecided   0.00 mm  12.50 mm",
    ]


def test_spans_table_columns_hold_the_json(capsys):
    code, out, _ = run(["spans", *SAMPLED, "--json"], capsys)
    data = json.loads(out)
    code, out, err = run(["spans", *SAMPLED], capsys)
    assert code == 0 and err == "" and ESC not in out
    title, header, *rows = out.splitlines()
    assert "certified: no" in title
    names = ["cable", "case", "faces", "box min x y z (m)", "box max x y z (m)", "volume (m³)"]
    starts = columns_of(header, [*names, "gap (µm)"])
    assert len(rows) == len(data["spans"]) == 8
    for row, span in zip(rows, data["spans"], strict=True):
        assert row[: starts[1]].strip() == span["cable"]
        # Right-aligned columns end under their header's end.
        ends = [start + len(name) for start, name in zip(starts, names, strict=False)]
        box_min = [float(v) for v in row[ends[2] : ends[3]].split()]
        box_max = [float(v) for v in row[ends[3] : ends[4]].split()]
        assert box_max == pytest.approx(span["box"]["max"], abs=5e-5)
        assert box_min == pytest.approx(span["box"]["min"], abs=5e-5)
        volume = row[ends[4] : ends[5]].strip()
        assert float(volume) == pytest.approx(span["volume"], abs=5e-4)
        assert row.endswith(" -")  # sampled: no certified gap


def test_table_text_is_plain_unwrapped_and_without_trailing_spaces():
    tab = table(["name", "value"], right=(1,))
    long = "x" * 300  # wider than any terminal: kept on one line
    tab.add_row(long, "1.000")
    tab.add_row("b", "22.500")
    text = table_text(tab)
    assert text.splitlines() == [
        "name" + " " * 296 + "   value",
        long + "   1.000",
        "b" + " " * 299 + "  22.500",
    ]
    assert ESC not in text
