"""Exact mode: the cables themselves against the links, over workspace × joints.

`search.verify_exact` is the entry point; the other modules hold its parts (see
``search``'s docstring and docs/exact.md): results, pair, upper, bounds, planes,
pieces, pair_search, runner, scheduler, pool, cancel."""
