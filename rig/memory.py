"""How ``rig calibrate`` keeps glibc's allocator from holding memory the calibration freed.

The tracking threads each allocate and free frame-sized buffers. glibc gives every thread
its own arena and keeps what a thread freed for that arena, so the main thread's refinement
and report could not reuse it: measured at 96 x 2048^2, the peak resident set (ru_maxrss)
was 332-393 MiB with the default arenas and 278-288 MiB with one arena taken before any
thread started and the freed memory returned before the report, in the same time. Both
calls do nothing on a C library other than glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import platform

_M_ARENA_MAX = -8  # mallopt's parameter number in glibc's malloc.h


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")


def share_one_allocator_arena() -> bool:
    """Every thread allocates from one arena from now on; True when the allocator took it.
    glibc fixes its arena limit when a second thread first allocates, so this is called
    before the process starts any thread."""
    libc = _glibc()
    return bool(libc is not None and libc.mallopt(_M_ARENA_MAX, 1))


def return_freed_memory() -> bool:
    """Give the memory freed so far back to the system; True when some was."""
    libc = _glibc()
    return bool(libc is not None and libc.malloc_trim(0))
