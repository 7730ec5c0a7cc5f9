"""Comparing JSON results across runs: `without_seconds`."""

from __future__ import annotations


def without_seconds(value):
    """A JSON result without its durations (the one part that differs run to run)."""
    if isinstance(value, dict):
        return {
            k: without_seconds(v)
            for k, v in value.items()
            if k not in ("timing", "elapsed_s", "seconds") and not k.endswith("_ms")
        }
    if isinstance(value, list):
        return [without_seconds(v) for v in value]
    return value
