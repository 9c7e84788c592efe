"""Where a timing was measured, for the records written next to it."""

from __future__ import annotations

import os
import platform
import subprocess

__all__ = ["cpu_model", "machine_info"]


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo, else lscpu, else platform), for recorded timings."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """The machine a measurement ran on: CPU model, cores, platform, Python, JAX, device."""
    import jax

    dev = jax.devices()[0]
    return dict(cpu=cpu_model(), cores=os.cpu_count(), platform=platform.platform(),
                python=platform.python_version(), jax=jax.__version__,
                device=f"{dev.platform}:{getattr(dev, 'device_kind', '')}")
