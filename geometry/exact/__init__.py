"""Exact mode: the cables themselves against the links, over workspace × joints."""
