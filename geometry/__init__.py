"""cablespan's exact core: numpy arrays and frozen dataclasses in, the same out.

Nothing in this package imports HTTP, pydantic or database code. Its compiled kernels
(`cablespan.geometry.compiled`) run from the module that ``cablespan warmup`` built ahead
of time, or else from numba's cache (`cablespan.geometry.kernel_cache`, set up before
the first kernel is made).
"""
