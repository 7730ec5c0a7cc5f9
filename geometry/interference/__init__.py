"""Interference checks beyond cable against device: cable against cable and cables
against the environment, certified over the workspace by one branch and bound over
pose boxes (docs/interference.md)."""
