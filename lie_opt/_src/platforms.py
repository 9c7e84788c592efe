"""The platform (cpu, gpu, tpu) a program is traced for, where a pass or a solver picks the
form that runs faster there."""

from __future__ import annotations

import jax

__all__ = ["default_platform"]


def default_platform() -> str:
    """The platform of JAX's default device: that of ``jax.default_device`` where one is set (a
    device or a platform name), else JAX's default backend. Read when a program is traced; the
    arguments of a jitted call are tracers then, and their devices unknown."""
    device = jax.config.jax_default_device
    if device is None:
        return jax.default_backend()
    return device if isinstance(device, str) else device.platform
