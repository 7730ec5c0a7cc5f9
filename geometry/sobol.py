"""The unscrambled Sobol points that exact mode measures at (docs/exact.md §6, §8).

Exact mode's scatter, paired starts and first-call guess measure the cable against the
link at the first 2**m points of the unscrambled d-dimensional Sobol sequence, which is
deterministic: scipy's ``qmc.Sobol(d, scramble=False).random_base2(m)``. Importing
``scipy.stats`` for it costs 0.4–1 s of CPU per process (every distribution of
scipy.stats loads with it), more than many verifications of an arm. So the points are
read from a table shipped beside the package data, ``data/sobol.npy``: the first
2**`TABLE_LOG2` points of the `TABLE_DIMS`-dimensional sequence, as integers over
2**`BITS` (scipy's own representation, so the floats are the same bits). Two
properties of the unscrambled sequence make one table serve every (d, m) it covers:
its first 2**m points are the first rows of any longer run, and its d-dimensional
points are the first d coordinates of the higher-dimensional ones (each coordinate
has its own direction numbers). Beyond the table, scipy computes them.
`tests/test_sobol.py` checks the table against scipy bit for bit; ``python -m
cablespan.geometry.sobol`` writes it again.
"""

from __future__ import annotations

import functools
import io
from importlib import resources

import numpy as np

# The table: the first 2**TABLE_LOG2 points of the TABLE_DIMS-dimensional sequence.
TABLE_LOG2 = 11
TABLE_DIMS = 32
# scipy's Sobol points are integers over 2**BITS (its default ``bits``).
BITS = 30
_TABLE = ("data", "sobol.npy")


def sobol(d: int, m: int) -> np.ndarray:
    """(2**m, d) the first 2**m points of the unscrambled d-dimensional Sobol sequence,
    bit for bit ``scipy.stats.qmc.Sobol(d, scramble=False).random_base2(m)``: from the
    shipped table when it covers (d, m), else from scipy."""
    if d < 1 or m < 0:
        raise ValueError(f"Sobol points need d >= 1 and m >= 0 (got d={d}, m={m})")
    if covers(d, m):
        return _table()[: 2**m, :d] * 2.0**-BITS
    return from_scipy(d, m)


def covers(d: int, m: int = TABLE_LOG2) -> bool:
    """Whether `sobol` (d, m) comes from the table, without scipy.stats."""
    return 1 <= d <= TABLE_DIMS and 0 <= m <= TABLE_LOG2


def from_scipy(d: int, m: int) -> np.ndarray:
    """The same points, computed by scipy (imports ``scipy.stats``)."""
    from scipy.stats import qmc

    return qmc.Sobol(d, scramble=False, bits=BITS).random_base2(m)


@functools.cache
def _table() -> np.ndarray:
    data = resources.files("cablespan.geometry").joinpath(*_TABLE).read_bytes()
    table = np.load(io.BytesIO(data), allow_pickle=False)
    table.setflags(write=False)
    return table


def table_from_scipy() -> np.ndarray:
    """(2**TABLE_LOG2, TABLE_DIMS) uint32: the table's integers, from scipy."""
    points = from_scipy(TABLE_DIMS, TABLE_LOG2) * 2.0**BITS
    ints = np.round(points)
    if not np.array_equal(ints, points):
        raise ValueError("scipy's Sobol points are not integers over 2**BITS")
    return ints.astype(np.uint32)


if __name__ == "__main__":  # python -m cablespan.geometry.sobol: write the table again
    path = resources.files("cablespan.geometry").joinpath(*_TABLE)
    with open(str(path), "wb") as out:
        np.save(out, table_from_scipy(), allow_pickle=False)
    print(f"wrote {path}")
