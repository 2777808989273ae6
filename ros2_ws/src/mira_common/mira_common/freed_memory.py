"""Give the memory a long computation freed back to the operating system.

glibc's malloc keeps freed blocks in its arenas (one per thread that allocated) instead of
returning them: after each NeRF fit and 121-view render the process's resident size stays near
its peak, and with several threads allocating it creeps up cycle after cycle.
``malloc_trim(0)`` returns the free pages (``bench/nerf_memory.py`` measures both ways,
``results/nerf-memory.md``). Where libc is not glibc this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _malloc_trim():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc.malloc_trim
    except (OSError, AttributeError):
        return None


def release_freed_memory() -> bool:
    """Return freed heap pages to the OS; True if glibc released any."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False
