"""Exact mode's house: modules of one responsibility each, at most 800 lines, no private
name imported from another module, and the engine behind its public interface."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

from cablespan.geometry.exact import pool, scheduler, search

REPO = Path(__file__).resolve().parents[1]
EXACT = REPO / "geometry" / "exact"


def test_every_module_of_exact_mode_is_at_most_800_lines():
    sizes = {p.name: len(p.read_text(encoding="utf-8").splitlines()) for p in EXACT.glob("*.py")}
    assert {"search.py", "pair_search.py", "scheduler.py", "pool.py", "results.py"} <= set(sizes)
    assert {name: n for name, n in sizes.items() if n > 800} == {}


def test_no_private_name_crosses_a_module_of_exact_mode_or_its_tests():
    """Neither exact mode's modules nor its tests import an underscore name from any
    first-party module (each module's own privates stay its own)."""
    files = [*EXACT.glob("*.py"), *(REPO / "tests").glob("test_exact*.py")]
    crossing = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("cablespan"):
                crossing += [f"{path.name}: {a.name}" for a in node.names if a.name[0] == "_"]
    assert crossing == []


def test_callers_imports_stay_where_they_were():
    """`cablespan.geometry.exact.search` still exports what the service, the designer's
    tools and `cablespan` import from it."""
    for name in (
        "verify_exact",
        "ExactOptions",
        "ExactVerification",
        "ExactPairResult",
        "ExactProgress",
        "Witness",
        "VERDICTS",
    ):
        assert name in search.__all__ and hasattr(search, name), name
    assert search.VERDICTS == ("collision", "clear", "undecided")


def test_the_shipped_engine_and_pools_implement_their_protocols():
    """`Scheduler` has the `PairEngine` call, `InlinePool` and `ForkPool` every call of
    `PairPool`, with the protocols' parameters; the default factory picks the pool by
    the number of workers, and a `ForkPool` forks no worker before its first round."""

    def params(fn) -> list[str]:
        return list(inspect.signature(fn).parameters)

    assert params(scheduler.Scheduler.run) == params(scheduler.PairEngine.run)
    for cls in (pool.InlinePool, pool.ForkPool):
        for call in ("idle", "pick", "submit", "collect", "close"):
            assert params(getattr(cls, call)) == params(getattr(pool.PairPool, call)), call
    assert isinstance(pool.open_pool(None, 1, None, None), pool.InlinePool)
    two = pool.open_pool(None, 2, None, None)
    assert isinstance(two, pool.ForkPool) and two.size == 2 and two.procs == []
    two.close()
    assert isinstance(scheduler.DEFAULT_ENGINE, scheduler.Scheduler)
