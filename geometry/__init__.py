"""cablespan's exact core: numpy arrays and frozen dataclasses in, the same out.

Nothing in this package imports HTTP, pydantic or database code.
"""
