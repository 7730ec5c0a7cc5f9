"""Certified checks along a platform trajectory: timed poses with their interpolation
and the device's joint keyframes, searched over time (docs/trajectories.md)."""
