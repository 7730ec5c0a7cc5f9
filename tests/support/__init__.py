"""Helpers shared by the test modules (pure functions, constants, the live-server and
browser drivers), imported as ``support.<module>``: tests/README.md."""
