"""Readers and writers: CASPR models, URDF packages and mesh files."""
