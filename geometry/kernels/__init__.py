"""Compiled kernels shared by span and exact mode: exact distances and point-in-mesh tests."""
