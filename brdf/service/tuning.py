"""Process settings of a server that shares its cores and allocates per request.

Idle thread pools that sleep instead of spinning
------------------------------------------------

numba's OpenMP threads (libgomp) and numpy's OpenBLAS threads busy-wait after each
parallel call, for milliseconds (OpenMP) to about a hundred milliseconds (OpenBLAS, after
the matrix products of a bake). In a server whose workers, event loop and clients share
a few cores, that spinning takes the cores from whoever has work: single-pair requests
wait for it and table lookups after a bake run slower. Both libraries read these variables
when they load, so :func:`quiet_idle_threads` must run before numpy is imported; a value
already set in the environment is kept.

Freed memory kept for the next request
--------------------------------------
A 65,536-pair request allocates about 10 MB of arrays and frees them again. glibc returns
freed blocks of that size to the kernel (mmap / heap trimming), so the next request pays
a page fault per 4 KiB page it touches, which for a cheap model costs as much as the
model's work. :func:`keep_freed_memory` raises glibc's mmap and trim thresholds
(``mallopt``: blocks up to 64 MiB come from the heap, and up to 128 MiB of freed heap is
kept) so that the blocks are reused. The cost is resident memory: up to the trim threshold
of freed heap stays with each worker.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

QUIET = {"OMP_WAIT_POLICY": "PASSIVE", "OPENBLAS_THREAD_TIMEOUT": "4"}


def quiet_idle_threads() -> None:
    """Set the :data:`QUIET` defaults in the environment (inherited by worker processes)."""
    for name, value in QUIET.items():
        os.environ.setdefault(name, value)


#: mallopt parameters (glibc malloc.h) and the values set
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 64 << 20
TRIM_THRESHOLD = 128 << 20


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds; False where the C library is not glibc."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
