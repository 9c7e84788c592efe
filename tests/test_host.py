"""lie_opt.reuse_host_memory: glibc's malloc keeps freed memory, so a repeated CPU program's large
buffers are not mapped and zero-filled on every call."""

import platform
import subprocess
import sys
from pathlib import Path

import pytest

import lie_opt

GLIBC = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
THP = Path("/sys/kernel/mm/transparent_hugepage/enabled")
HUGE_PAGES_ALWAYS = THP.exists() and "[always]" in THP.read_text()

# A fresh process, with the setting first or not at all: a 48 MiB block taken from malloc, written
# and freed, again and again; the minor page faults per round (after two) and the block's pages.
# Without the setting each round maps the block afresh; with it the heap's memory is reused.
ROUNDS = """
import ctypes, resource, sys
import numpy as np, lie_opt
applied = lie_opt.reuse_host_memory(np.int64(512)) if sys.argv[1] == "on" else None  # any integer
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes = (ctypes.c_void_p,)
size = 48 << 20
def round_():
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    libc.free(block)
round_(); round_()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    round_()
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5, applied,
      size // resource.getpagesize())
"""


def _rounds(setting: str) -> list[str]:
    return subprocess.run([sys.executable, "-c", ROUNDS, setting], capture_output=True, text=True,
                          check=True).stdout.split()


@pytest.mark.skipif(not GLIBC, reason="the setting is glibc's")
@pytest.mark.skipif(HUGE_PAGES_ALWAYS, reason="huge pages fault once per 2 MiB")
def test_reuse_host_memory_reuses_freed_large_blocks():
    (off, _, pages), (on, applied, _) = _rounds("off"), _rounds("on")
    assert applied == "True"
    assert float(off) > 0.5 * int(pages)  # the block mapped and zero-filled every round
    assert float(on) < 0.05 * int(pages)


@pytest.mark.parametrize("bad, error", [(-1, ValueError), (2048, ValueError), (1.5, TypeError),
                                        (True, TypeError), ("512", TypeError)])
def test_reuse_host_memory_names_a_bad_argument(bad, error):
    with pytest.raises(error, match="top_pad_mib"):
        lie_opt.reuse_host_memory(bad)
