"""The one pytree mechanism: frozen dataclasses whose fields are children unless marked static.

Static fields (topology, sizes, names, options) are hashable metadata and part of every jit
cache key; the other fields are pytree children (arrays, or pytrees of arrays).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax
import numpy as np

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is pytree metadata rather than a child."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass registered as a pytree (with keys).

    A class that validates its input may define its own ``__init__`` (set fields with
    :func:`set_fields`); unflattening bypasses ``__init__``, so traced leaves are never re-checked.
    """
    own_init = "__init__" in cls.__dict__
    cls = dataclasses.dataclass(frozen=True, eq=False, init=not own_init)(cls)
    fields = dataclasses.fields(cls)
    children = tuple(f.name for f in fields if not f.metadata.get("static", False))
    static = tuple(f.name for f in fields if f.metadata.get("static", False))

    def flatten_with_keys(obj):
        kids = [(jax.tree_util.GetAttrKey(k), getattr(obj, k)) for k in children]
        return kids, tuple(getattr(obj, k) for k in static)

    def flatten(obj):
        return [getattr(obj, k) for k in children], tuple(getattr(obj, k) for k in static)

    def unflatten(aux, leaves):
        obj = object.__new__(cls)
        set_fields(obj, **dict(zip(static, aux)), **dict(zip(children, leaves)))
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def set_fields(obj: Any, **values: Any) -> None:
    """Set fields of a frozen dataclass instance (for constructors and :func:`replace`)."""
    for k, v in values.items():
        object.__setattr__(obj, k, v)


def replace(obj: T, **changes: Any) -> T:
    """A copy of ``obj`` with ``changes``; like ``dataclasses.replace`` but never calls
    ``__init__`` (the values are taken as given: callers validate them)."""
    new = object.__new__(type(obj))
    set_fields(new, **{f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})
    set_fields(new, **changes)
    return new


def device_array(value: Any) -> jax.Array:
    """``jnp.asarray(value)`` for a concrete value, by ``jax.device_put`` of a private numpy copy:
    it compiles nothing, where ``jnp.asarray`` compiles a small program for every new shape
    (model and problem construction would pay ~10 ms per field), and the copy keeps the result
    from sharing memory with the caller's array (``device_put`` may alias a CPU buffer). Traced
    values go through ``jnp.asarray``; jax Arrays are returned as they are."""
    if isinstance(value, (jax.core.Tracer, jax.Array)):
        return jax.numpy.asarray(value)
    return jax.device_put(np.array(value, copy=True))
