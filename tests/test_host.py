"""lie_opt.reuse_host_memory: glibc's malloc keeps freed memory, so a repeated CPU program's large
buffers are not mapped and zero-filled on every call."""

import platform
import subprocess
import sys

import pytest

import lie_opt

GLIBC = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"

# One process (the setting is process-wide and lasting): a jitted program with a 64 MiB output,
# the minor page faults per call before and after the setting (each after two warm-up calls).
FAULTS = """
import resource, jax, jax.numpy as jnp, numpy as np, lie_opt
f = jax.jit(lambda x: x * 2.0 + 1.0)
x = jnp.ones(8 << 20)
def faults():
    for _ in range(2):
        f(x).block_until_ready()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        f(x).block_until_ready()
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5
off = faults()
applied = lie_opt.reuse_host_memory(np.int64(512))  # any integer
print(off, faults(), applied)
"""


@pytest.mark.skipif(not GLIBC, reason="the setting is glibc's")
def test_reuse_host_memory_stops_the_page_faults_of_large_buffers():
    out = subprocess.run([sys.executable, "-c", FAULTS], capture_output=True, text=True, check=True)
    off, on, applied = out.stdout.split()
    assert applied == "True"
    assert float(off) > 4000  # a fresh 64 MiB mapping per call: 16384 pages of 4 KiB
    assert float(on) < float(off) / 10


@pytest.mark.parametrize("bad, error", [(-1, ValueError), (2048, ValueError), (1.5, TypeError),
                                        (True, TypeError), ("512", TypeError)])
def test_reuse_host_memory_names_a_bad_argument(bad, error):
    with pytest.raises(error, match="top_pad_mib"):
        lie_opt.reuse_host_memory(bad)
