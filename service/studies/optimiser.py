"""The optimiser mode of a study (docs/studies.md §5): scipy's differential evolution.

It maximises the certified minimum clearance, the lower bound ``min_clearance_lower_m``
of every point's verification, subject to no collision: every pair of the point
``clear``. The function minimised is

* ``-min_clearance_lower_m`` for a point whose every pair is clear (at most 0);
* ``1 + (pairs not clear)`` for any other point (above every feasible value, and
  smaller the fewer pairs remain to clear);
* ``FAILED`` for a point that is not a valid design,

so a point with every pair clear always beats one without, and among those the
largest certified clearance wins. Each generation's population is verified as one
batch on the study's workers (scipy's ``workers`` map, ``updating="deferred"``);
with its ``seed`` the search is deterministic, so a study resumed after a restart
replays the evaluations already stored (same index, same values) instead of running
them again. The budget is ``max_verifications``: the initial population and the
generations that fit in it (no local polish, which would spend more).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from cablespan.geometry.errors import InputError
from scipy.optimize import differential_evolution

if TYPE_CHECKING:
    from cablespan.service.studies.document import Study

FAILED = 1e6


def objective(row: Mapping[str, Any]) -> float:
    """The value minimised for one row (module docstring)."""
    if row["status"] != "ok":
        return FAILED
    if row["feasible"]:
        return -float(row["min_clearance_lower_m"])
    return 1.0 + float(row["n_contact"] + row["n_collision"] + row["n_undecided"])


def generations(study: Study) -> tuple[int, int]:
    """(population, generations after the first) that fit in ``max_verifications``."""
    spec = study.optimise
    d = len(study.parameters)
    population = spec.popsize * d
    if spec.max_verifications < 2 * population:
        raise InputError(
            "optimise.max_verifications",
            f"= {spec.max_verifications}: less than two generations of {population} points "
            f"(popsize {spec.popsize} x {d} parameters)",
        )
    return population, spec.max_verifications // population - 1


def optimise(
    study: Study,
    runner: Any,
    on_row: Callable[[dict[str, Any]], None],
    cancel: Callable[[], bool] | None = None,
    stored: Mapping[int, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Run the search on ``runner`` (a `cablespan.service.studies.engine.PointRunner`);
    every verification's row goes to ``on_row`` (index: the
    evaluation's rank). ``stored``: rows of an earlier run of the same study, by
    index, replayed when their values match. Returns ``{"x", "fun", "evaluations"}``."""
    spec = study.optimise
    _, maxiter = generations(study)
    stored = dict(stored or {})
    count = [0]

    def evaluate_batch(_func: Any, xs: Any) -> list[float]:
        xs = [np.asarray(x, dtype=np.float64) for x in xs]
        first = count[0]
        count[0] += len(xs)
        rows: dict[int, dict[str, Any]] = {}
        todo = []
        for k, x in enumerate(xs):
            index = first + k
            old = stored.get(index)
            if old is not None and all(
                old[p.path] == float(v) for p, v in zip(study.parameters, x, strict=True)
            ):
                rows[index] = old
            else:
                todo.append((index, x))

        def keep(row: dict[str, Any]) -> None:
            rows[int(row["index"])] = row
            on_row(row)

        if todo:
            runner.run(todo, keep, cancel)
        return [objective(rows[first + k]) for k in range(len(xs))]

    result = differential_evolution(
        _unused,
        bounds=[(p.lower, p.upper) for p in study.parameters],
        popsize=spec.popsize,
        maxiter=maxiter,
        seed=spec.seed,
        polish=False,
        updating="deferred",
        workers=evaluate_batch,
        tol=0.0,
        atol=-1.0,  # never "converged": the budget, not the spread, ends the search
    )
    return {"x": result.x.tolist(), "fun": float(result.fun), "evaluations": count[0]}


def _unused(x: np.ndarray) -> float:  # the batches are evaluated by `evaluate_batch`
    raise AssertionError("evaluated in batches")
