"""Host memory for programs that run on the CPU.

XLA's CPU runtime allocates each call's outputs and temporaries with the C library's malloc.
glibc serves blocks above its mmap threshold (32 MiB at most by default), and in the threads
XLA runs on blocks beyond their own heaps (64 MiB each), as fresh mappings, and hands freed heap
memory back to the kernel, so a batched pass whose buffers are tens of megabytes (the full
second-derivative tensor of 1024 states, the first derivatives of a long chain) has its pages
mapped and zero-filled anew on every call. :func:`reuse_host_memory` makes
malloc keep that memory for the next call.
"""

from __future__ import annotations

import ctypes
import numbers
import sys

__all__ = ["reuse_host_memory"]

# mallopt parameters of glibc's <malloc.h>.
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -2, -3, -4, -8
_INT_MAX = 2**31 - 1


def reuse_host_memory(top_pad_mib: int = 512) -> bool:
    """Have glibc's malloc serve every thread from its one main heap, serve large blocks from
    it too (an mmap threshold of 1 GiB, or no mappings at all where glibc refuses a threshold
    above 32 MiB, before 2.35), grow it ``top_pad_mib`` MiB at a time and keep what is freed (up
    to 2 GiB at its top), so that the buffers of a repeated CPU program are reused instead of
    mapped and zero-filled on every call (benchmarks/results/host_memory_cpu/).

    Process-wide and lasting: memory the process frees stays with it (its resident size keeps
    its peak). Call it once, at the start, before JAX runs anything (threads that have allocated
    keep their own heaps); it changes no result.

    Args:
      top_pad_mib: how much the heap grows beyond each request, in MiB (0 to 2047).
    Returns:
      True where every setting was applied (Linux with glibc); False where the C library is
      not glibc (nothing changed) or glibc refused a setting (the others applied).
    """
    if isinstance(top_pad_mib, bool) or not isinstance(top_pad_mib, numbers.Integral):
        raise TypeError(f"top_pad_mib: expected an int (MiB), got {top_pad_mib!r}")
    if not 0 <= top_pad_mib <= _INT_MAX >> 20:
        raise ValueError(f"top_pad_mib: expected 0 to {_INT_MAX >> 20} MiB, got {top_pad_mib}")
    top_pad_mib = int(top_pad_mib)
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None)
    except OSError:
        return False
    # glibc only: musl's mallopt accepts nothing.
    if not (hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallopt")):
        return False
    mallopt = libc.mallopt
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    large = mallopt(_M_MMAP_THRESHOLD, 1 << 30) == 1 or mallopt(_M_MMAP_MAX, 0) == 1
    settings = ((_M_ARENA_MAX, 1), (_M_TRIM_THRESHOLD, _INT_MAX), (_M_TOP_PAD, top_pad_mib << 20))
    applied = [mallopt(param, value) == 1 for param, value in settings]  # each, then all
    return large and all(applied)
