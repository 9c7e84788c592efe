"""Input checks shared by every entry point: each raises a ValueError naming the argument."""

from __future__ import annotations

import operator
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

if TYPE_CHECKING:
    from .model import Model

__all__ = ["check_state", "check_f_ext", "check_weight", "check_count", "check_nonnegative", "check_finite",
           "as_int"]


def as_int(value: Any) -> int | None:
    """``value`` as a Python int if it is an integer (Python, numpy or a concrete jax scalar),
    else None (bools, fractions, strings, None)."""
    try:
        return None if isinstance(value, (bool, np.bool_)) else int(operator.index(value))
    except TypeError:
        return None


def check_count(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as a Python int >= ``minimum``: ints and numpy ints; bools, fractions, strings
    and traced values raise naming ``name`` (a count sets a program's structure, so it is static)."""
    if isinstance(value, jax.core.Tracer):
        raise ValueError(f"{name}: expected a static int (it shapes the compiled program), got a traced value")
    k = as_int(value)
    if k is None or k < minimum:
        raise ValueError(f"{name}: expected an int >= {minimum}, got {value!r}")
    return k


def check_nonnegative(name: str, value: Any, positive: bool = False) -> Any:
    """``value`` unchanged if it is a finite real number >= 0 (> 0 with ``positive``); else a
    ValueError naming ``name``. A traced value passes: inside jit it is data."""
    if isinstance(value, jax.core.Tracer):
        return value
    try:  # real numbers only: no strings, bools, complex or arrays
        a = None if isinstance(value, (str, bytes, bool, np.bool_)) else np.asarray(value)
    except (TypeError, ValueError):
        a = None
    real = a is not None and a.ndim == 0 and (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating))
    v = float(a) if real else None
    if v is None or not np.isfinite(v) or v < 0 or (positive and v == 0):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{name}: expected a finite number {bound}, got {value!r}")
    return value


def check_finite(name: str, value: ArrayLike) -> ArrayLike:
    """``value`` unchanged where every entry is finite (a traced value passes); else a
    ValueError naming ``name``."""
    if not isinstance(value, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(value))):
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
    return value


def check_state(model: "Model", **arrays: ArrayLike) -> tuple[Array, ...]:
    """Check at trace time that each named argument has shape (n,) and a float dtype."""
    out = []
    for name, a in arrays.items():
        a = jnp.asarray(a)
        if a.shape != (model.n,):
            raise ValueError(f"{name}: expected shape ({model.n},) for this model, got {a.shape}")
        if not jnp.issubdtype(a.dtype, jnp.floating):
            raise ValueError(f"{name}: expected a floating dtype, got {a.dtype}")
        out.append(a)
    return tuple(out)


def check_f_ext(model: "Model", f_ext: ArrayLike | None) -> Array | None:
    """None, or f_ext as an (n, 6) array of link wrenches; any other shape raises naming it."""
    if f_ext is None:
        return None
    f_ext = jnp.asarray(f_ext)
    if f_ext.shape != (model.n, 6):
        raise ValueError(f"f_ext: expected shape ({model.n}, 6), got {f_ext.shape}")
    return check_finite("f_ext", f_ext)



def check_weight(name: str, weight: ArrayLike | None, m: int) -> np.ndarray:
    """W as an (m, m) symmetric positive definite array from None (identity), (m,) (a
    diagonal) or (m, m); anything else raises a ValueError naming ``name``."""
    if weight is None:
        return np.eye(m)
    w = np.asarray(weight, dtype=np.float64)
    w = np.diag(w) if w.shape == (m,) else w
    if w.shape != (m, m):
        raise ValueError(f"{name}: expected shape ({m},) or ({m}, {m}), got {np.shape(weight)}")
    if not np.all(np.isfinite(w)) or not np.allclose(w, w.T) or np.linalg.eigvalsh(0.5 * (w + w.T))[0] <= 0:
        raise ValueError(f"{name}: W must be symmetric positive definite")
    return w
