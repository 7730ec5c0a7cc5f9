"""cablespan's exact core: numpy arrays and frozen dataclasses in, the same out.

Nothing in this package imports HTTP, pydantic or database code.
"""

from cablespan.geometry import kernel_cache

# Before any kernel module is imported: numba's cache=True needs a cache location when a
# kernel is defined (geometry/kernel_cache.py).
kernel_cache.install()
