"""A study's results as one table: a row per point, sorted by index (docs/studies.md §3).

The columns are `cablespan.service.studies.points.point_columns`: the index and
status, each parameter's value (named by its path), the verdict counts, whether
every pair is clear (``feasible``), the certified minimum clearance interval, the
worst pair and its interval, the work used (span mode's queries, exact mode's
nodes), the span set and, for a failed point, the error's field and message.
`table` builds the `pyarrow.Table` (float64 values, int64 counts, nullable strings);
`to_csv` and `to_parquet` write its bytes.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
from cablespan.geometry.design.study_space import Parameter
from cablespan.service.studies.points import ROW_COLUMNS, VERDICTS

_TYPES: dict[str, pa.DataType] = {
    "index": pa.int64(),
    "status": pa.string(),
    **{f"n_{v}": pa.int64() for v in VERDICTS},
    "feasible": pa.bool_(),
    "min_clearance_lower_m": pa.float64(),
    "min_clearance_upper_m": pa.float64(),
    "worst_device": pa.string(),
    "worst_cable": pa.string(),
    "worst_link": pa.string(),
    "worst_lower_m": pa.float64(),
    "worst_upper_m": pa.float64(),
    "work": pa.int64(),
    "spans_id": pa.string(),
    "error_field": pa.string(),
    "error_message": pa.string(),
}


def schema(parameters: Sequence[Parameter]) -> pa.Schema:
    """The table's schema: the fixed columns around one float64 column per parameter."""
    fields = [pa.field(c, _TYPES[c]) for c in ROW_COLUMNS[:2]]
    fields += [pa.field(p.path, pa.float64()) for p in parameters]
    fields += [pa.field(c, _TYPES[c]) for c in ROW_COLUMNS[2:]]
    return pa.schema(fields)


def table(rows: Sequence[dict[str, Any]], parameters: Sequence[Parameter]) -> pa.Table:
    """The rows (any order) as one table sorted by index."""
    ordered = sorted(rows, key=lambda r: int(r["index"]))
    sch = schema(parameters)
    return pa.table({f.name: pa.array([r.get(f.name) for r in ordered], f.type) for f in sch})


def to_csv(tbl: pa.Table) -> bytes:
    """The table as CSV (a header line, then one line per point)."""
    sink = io.BytesIO()
    pa_csv.write_csv(tbl, sink)
    return sink.getvalue()


def to_parquet(tbl: pa.Table) -> bytes:
    """The table as Parquet (zstd)."""
    sink = io.BytesIO()
    pq.write_table(tbl, sink, compression="zstd")
    return sink.getvalue()


def summary(rows: Sequence[dict[str, Any]], parameters: Sequence[Parameter]) -> dict[str, Any]:
    """What a study found: points done and failed, the feasible ones (every pair
    clear), the best feasible point (largest certified minimum clearance, its lower
    bound; the smallest index among equals) and its values."""
    ok = [r for r in rows if r["status"] == "ok"]
    feasible = [r for r in ok if r["feasible"]]
    best = max(
        feasible,
        key=lambda r: (r["min_clearance_lower_m"], -int(r["index"])),
        default=None,
    )
    return {
        "points": len(rows),
        "failed": len(rows) - len(ok),
        "feasible": len(feasible),
        "best": None
        if best is None
        else {
            "index": int(best["index"]),
            "values": {p.path: best[p.path] for p in parameters},
            "min_clearance_lower_m": best["min_clearance_lower_m"],
            "min_clearance_upper_m": best["min_clearance_upper_m"],
        },
    }
