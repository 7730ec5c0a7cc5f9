"""One pair's exact search, built as `verify_exact` builds it, for the tests of its
pieces (tilted planes, the cut cable, the rounds): the public `PairSearch`."""

from __future__ import annotations

import numpy as np
from cablespan.geometry.exact.pair_search import PairSearch
from cablespan.geometry.options import ExactOptions
from cablespan.geometry.span_mode.search import LinkGeometry


def pair_search(spans, sweep, cable: int, ell: int, clearance: bool = True) -> PairSearch:
    coeffs = sweep.motion_bounds(np.asarray(sweep.lower)[None], np.asarray(sweep.upper)[None])
    return PairSearch(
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
