"""Test configuration: one deterministic hypothesis profile for the whole suite."""

from hypothesis import settings

settings.register_profile("cablespan", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("cablespan")
