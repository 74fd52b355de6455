"""The C allocator's settings for suspscan's own processes: the command line and the
local batch workers, and each task on a Dask worker for its duration. A library
caller's process is left as it is.

An analysis makes many whole-log numpy temporaries (an hour at 1 kHz: 29 MB a column,
58 MB a pair), each freed at once. glibc's malloc maps a block above its mmap threshold
(which slides up to 32 MiB) afresh and unmaps it on free, so each such temporary's pages
are faulted in and zeroed by the kernel again: on one hour, 16-20 % of the CPU samples
were the kernel clearing pages (``perf record``). Kept in the heap instead, a freed block
is reused as it is. Blocks over 64 MiB made in a thread other than the main one are still
mapped each time (a thread's arena cannot hold them).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
from collections.abc import Iterator

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4
"""mallopt's parameters (glibc's <malloc.h>)."""
TRIM_THRESHOLD = (1 << 31) - 1
"""Free memory at the top of the heap is given back to the system only beyond this (the
largest value mallopt takes). [B]"""
DEFAULT_MMAP_MAX, DEFAULT_TRIM_THRESHOLD = 65536, 128 * 1024
"""glibc's defaults, restored after a task in a process that is not suspscan's own. [-, B]"""


@functools.cache
def _glibc() -> ctypes.CDLL | None:
    try:
        libc = ctypes.CDLL(None)  # the process's own symbols, the C library's among them
    except OSError:
        return None
    return libc if hasattr(libc, "gnu_get_libc_version") else None  # musl, macOS: not glibc


def keep_freed_memory() -> bool:
    """Have glibc's malloc serve every block from the heap and keep what is freed for
    reuse (``M_MMAP_MAX`` 0, a trim threshold of 2 GiB), for the rest of the process;
    True when set, False where the C library is not glibc.

    Measured on one hour of two sensors at 1 kHz with the reports
    (``benchmarks/bench_stages.py --against`` 72f454a, before it, best of 3 a side in
    turn on a busy 2-core machine, ``benchmarks/results/stages.md``): 19.6 / 11.1 s wall
    / CPU against 21.9 / 12.1 s, the peak RSS 1068 MB against 1062 MB.
    """
    libc = _glibc()
    return (
        libc is not None and bool(libc.mallopt(M_MMAP_MAX, 0)) and bool(libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    )


def give_back_freed_memory() -> None:
    """Return the heap's free memory to the system (``malloc_trim``): after each log of a
    batch worker, so that a long batch holds one log's memory, not its high-water mark."""
    libc = _glibc()
    if libc is not None:
        libc.malloc_trim(0)


@contextlib.contextmanager
def freed_memory_kept() -> Iterator[None]:
    """:func:`keep_freed_memory` for one task in a process that is not suspscan's own (a
    Dask worker): afterwards the free memory is given back and glibc's settings are those
    the environment gave (Dask's nanny sets ``MALLOC_TRIM_THRESHOLD_``) or its defaults.
    The settings are the process's: tasks running at once in threads share them."""
    kept = keep_freed_memory()
    try:
        yield
    finally:
        libc = _glibc()
        if kept and libc is not None:
            trim = os.environ.get("MALLOC_TRIM_THRESHOLD_", "")
            libc.mallopt(M_MMAP_MAX, int(os.environ.get("MALLOC_MMAP_MAX_", DEFAULT_MMAP_MAX)))
            libc.mallopt(M_TRIM_THRESHOLD, int(trim) if trim.isdigit() else DEFAULT_TRIM_THRESHOLD)
            libc.malloc_trim(0)
