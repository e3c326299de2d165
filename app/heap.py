"""Give the heap a plan freed back to the operating system (glibc's ``malloc_trim``).

A plan allocates and frees tens of MiB of short-lived buffers (flow frames and their drawn
images, the IK's and lifting's arrays, encoded messages). glibc keeps freed blocks in its
arenas for reuse, so without a trim the studio's resident memory sits 60–100 MiB above what
it holds (measured: ``sadiff-bench studio``, README). ``malloc_trim(0)`` returns them in about
5–8 ms here. Elsewhere (another C library, macOS, Windows) this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

__all__ = ["release_freed_heap"]


@functools.cache
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def release_freed_heap() -> bool:
    """Return freed heap pages to the OS; whether the C library could (glibc only)."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
