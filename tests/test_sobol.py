"""The shipped table of unscrambled Sobol points (`cablespan.geometry.sobol`) against
scipy's own, bit for bit, for every (dimensions, points) it serves; and exact mode on a
chain without importing scipy.stats."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from cablespan.geometry.sobol import (
    TABLE_DIMS,
    TABLE_LOG2,
    covers,
    from_scipy,
    sobol,
    table_from_scipy,
)
from scipy.stats import qmc


def test_the_table_is_scipys_sequence():
    """The file shipped is what scipy computes now (``python -m cablespan.geometry.sobol``
    writes it again), and every (d, m) it covers gives scipy's points exactly, as
    ``qmc.Sobol(d, scramble=False).random_base2(m)`` with scipy's defaults."""
    assert np.array_equal(sobol(TABLE_DIMS, TABLE_LOG2) * 2.0**30, table_from_scipy())
    for d in range(1, TABLE_DIMS + 1):
        for m in range(0, TABLE_LOG2 + 1):
            assert covers(d, m)
            want = qmc.Sobol(d, scramble=False).random_base2(m)
            got = sobol(d, m)
            assert got.dtype == np.float64 and got.shape == (2**m, d)
            assert np.array_equal(got, want), (d, m)


def test_beyond_the_table_scipy_computes_them():
    assert not covers(TABLE_DIMS + 1) and not covers(3, TABLE_LOG2 + 1) and not covers(0)
    assert np.array_equal(sobol(TABLE_DIMS + 1, 4), from_scipy(TABLE_DIMS + 1, 4))
    assert np.array_equal(sobol(2, TABLE_LOG2 + 1), from_scipy(2, TABLE_LOG2 + 1))
    with pytest.raises(ValueError, match="d >= 1"):
        sobol(0, 3)


def test_an_arm_is_verified_without_scipy_stats():
    """Exact mode on the UR5 at ±30° (its searches scatter, paired starts, and a first
    call on two workers guesses its longest pairs) never imports scipy.stats, whose
    import alone costs a chain's verification 0.4–1 s."""
    code = (
        "import sys; sys.path.insert(0, 'tests')\n"
        "from support.robot_packages import arm_scene\n"
        "from cablespan.geometry.exact.search import verify_exact\n"
        "from cablespan.geometry.options import ExactOptions\n"
        "from cablespan.geometry.spans.span_set import compute_spans\n"
        "robot, ws, sweep = arm_scene('ur5', 'home30')\n"
        "opts = ExactOptions(workers=2, max_nodes=300)\n"
        "res = verify_exact(compute_spans(robot, ws), sweep, opts)\n"
        "assert res.nodes > 0\n"
        "print('scipy.stats' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split()[-1] == "False"
