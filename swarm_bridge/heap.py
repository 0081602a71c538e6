"""Keep freed heap memory for reuse: glibc's malloc thresholds for numpy's large temporaries.

glibc serves an allocation above ``M_MMAP_THRESHOLD`` (128 KiB at start, raised as such
blocks are freed) from fresh mmap pages, and gives the top of its heap back to the system
once more than ``M_TRIM_THRESHOLD`` is free there. The numerical simulator's flock law
makes and frees dozens of temporaries of 80 KiB to 1 MiB per tick (the (M, Q) and
(2, M, Q) arrays of 100 agents), so that the memory went back and forth between the heap
and the system, each reuse a page fault per 4 KiB: 735 000 minor faults and 1.5 CPU-s of
system time in ``sim --config configs/spaced.toml --n 100 --duration 120`` (about 20 %
of the law's CPU; issue 10). Fixed high thresholds keep the freed memory in the heap,
where the next tick's temporaries find it: 23 000 faults, 0.14 s.

The numbers computed are the same; only where the memory comes from changes. The cost is
that a process keeps up to :data:`TRIM_THRESHOLD` of freed memory instead of returning it.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
"""glibc's ``mallopt`` parameter numbers (malloc.h)."""
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 1024 * 1024
"""bytes: allocations up to this come from the heap (glibc's largest allowed value on
64-bit systems, HEAP_MAX_SIZE / 2)."""
TRIM_THRESHOLD = 256 * 1024 * 1024
"""bytes: the free memory at the top of the heap kept before any is returned."""


def keep_freed_memory() -> bool:
    """Set the thresholds for this process; False (nothing changed) where the C library
    has no ``mallopt`` (not glibc) or refuses a value."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"))
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
