"""A persistent compilation cache: compiled solves are stored on disk and reused by later runs."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["enable_compilation_cache", "default_cache_dir"]


def default_cache_dir() -> Path:
    """``$LIE_OPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/lie_opt/jax``, else ``~/.cache/lie_opt/jax``."""
    if os.environ.get("LIE_OPT_CACHE_DIR"):
        return Path(os.environ["LIE_OPT_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lie_opt" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default :func:`default_cache_dir`)
    for every program that takes 0.5 s or more to compile; returns the folder, or None when
    ``LIE_OPT_NO_CACHE=1`` turns it off. JAX writes each entry atomically, so several processes
    may share the folder. It affects every later compilation in the process, yours included."""
    if os.environ.get("LIE_OPT_NO_CACHE") == "1":
        return None
    import jax

    folder = Path(path).expanduser() if path is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
