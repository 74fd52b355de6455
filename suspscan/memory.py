"""The C allocator's settings for suspscan's own processes: the command line and the
batch workers (local or on Dask). A library caller's process is left as it is.

An analysis makes many whole-log numpy temporaries (an hour at 1 kHz: 29 MB a column,
58 MB a pair), each freed at once. glibc's malloc maps every block above its mmap
threshold (at most 32 MiB) afresh and unmaps it on free, so each temporary's pages are
faulted in and zeroed by the kernel again: on one hour, 20 % of the CPU samples were the
kernel clearing pages (``perf record``), and the analysis took 4.8 s of system time.
Kept in the heap instead, a freed block is reused as it is.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4
"""mallopt's parameters (glibc's <malloc.h>)."""
TRIM_THRESHOLD = (1 << 31) - 1
"""Free memory at the top of the heap is given back to the system only beyond this (the
largest value mallopt takes). [B]"""


@functools.cache
def keep_freed_memory() -> bool:
    """Have glibc's malloc serve every block from the heap and keep what is freed for
    reuse (``M_MMAP_MAX`` 0, a trim threshold of 2 GiB), once a process; True when set.
    No-op (False) where the C library is not glibc.

    Measured on one hour of two sensors at 1 kHz (``suspscan analyze``, the reports
    written, against the commit before, in turn, two runs a side on a busy 2-core
    machine): system time 4.4 / 4.0 -> 2.5 / 2.4 s, wall 19.2 / 21.2 -> 16.6 / 18.6 s,
    peak RSS 1098 / 1096 -> 1164 / 1164 MB (freed blocks stay in the heap), the
    summary the same. It also undoes the ``MALLOC_TRIM_THRESHOLD_`` that Dask's nanny
    gives its workers, which pins the mmap threshold at 128 KiB (20 ten-minute logs on a
    LocalCluster took 1.53x the local workers' time so, 1.13x now, one run each).
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    if not hasattr(libc, "gnu_get_libc_version"):  # musl, macOS: other allocators
        return False
    return bool(libc.mallopt(M_MMAP_MAX, 0)) and bool(libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
