"""One pair's exact search, built as `verify_exact` builds it, for the tests of its
pieces (tilted planes, the cut cable, the rounds)."""

from __future__ import annotations

import numpy as np
from cablespan.geometry.exact.search import ExactOptions, _PairSearch
from cablespan.geometry.span_mode.search import LinkGeometry


def pair_search(spans, sweep, cable: int, ell: int, clearance: bool = True) -> _PairSearch:
    coeffs = sweep.motion_bounds(np.asarray(sweep.lower)[None], np.asarray(sweep.upper)[None])
    return _PairSearch(
        spans,
        cable,
        sweep,
        ell,
        LinkGeometry(sweep.device.links[ell]),
        coeffs[0, ell],
        float(spans.robot.radii[cable]),
        0.0,
        ExactOptions(clearance=clearance),
    )
