"""The one place that walks the kinematic tree.

``forward_walk`` visits links root-to-leaves, each seeing its parent's output;
``backward_walk`` visits leaves-to-root, each seeing the sum of what its children sent it.
Both run either as a static Python loop (fastest to run for small trees; XLA sees straight-line
code) or as a ``lax.scan`` over links (compile time independent of n), as the model's static
``tree_walk`` field says ("loop", "scan", or "auto": loop up to ``AUTO_SCAN_THRESHOLD`` links).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:
    from .model import Model

PyTree = Any

WALKS = ("auto", "loop", "scan")
# "auto": Python loop up to this many links, lax.scan beyond (compile time grows with an
# unrolled loop). A single solve's program compiles 20-50 % faster as a scan from about six
# links on and runs as fast, but a CPU batch of 256 solves of a 7-link chain runs 1.5x slower
# scanned (benchmarks/results/tree_walk_cpu/); so "auto" keeps the loop, and one-off solves
# (the command line) ask for the scan.
AUTO_SCAN_THRESHOLD = 16


def uses_scan(model: "Model") -> bool:
    """Whether the model's walks are traced as ``lax.scan`` (else as an unrolled loop)."""
    mode, n = model.tree_walk, model.n
    return mode == "scan" or (mode == "auto" and n > AUTO_SCAN_THRESHOLD)


def _index(tree: PyTree, i) -> PyTree:
    return jax.tree.map(lambda a: a[i], tree)


def forward_walk(
    model: "Model",
    step: Callable[[PyTree, PyTree], PyTree],
    base: PyTree,
    xs: PyTree,
) -> PyTree:
    """out_i = step(out_parent(i), xs_i) with out_{-1} = base; returns outputs stacked (n, ...)."""
    parents, n = model.parents, model.n
    if not uses_scan(model):
        outs: list[PyTree] = []
        for i, p in enumerate(parents):
            outs.append(step(base if p < 0 else outs[p], _index(xs, i)))
        return jax.tree.map(lambda *a: jnp.stack(a), *outs)

    slots = np.array([p if p >= 0 else n for p in parents], dtype=np.int32)
    buf = jax.tree.map(lambda b: jnp.zeros((n + 1,) + jnp.shape(b), jnp.result_type(b)).at[n].set(b), base)

    def body(buf, inp):
        i, p, x = inp
        out = step(_index(buf, p), x)
        buf = jax.tree.map(lambda B, o: B.at[i].set(o), buf, out)
        return buf, out

    _, outs = jax.lax.scan(body, buf, (jnp.arange(n), jnp.asarray(slots), xs))
    return outs


def backward_walk(
    model: "Model",
    step: Callable[[PyTree, PyTree], tuple[PyTree, PyTree]],
    zero: PyTree,
    xs: PyTree,
) -> PyTree:
    """(out_i, up_i) = step(sum of up_c over children c of i, xs_i), leaves first; ``zero`` is
    the empty sum. Returns out stacked (n, ...) in link order."""
    parents, n = model.parents, model.n
    if not uses_scan(model):
        acc: list[PyTree] = [zero] * n
        outs: list[PyTree] = [None] * n
        for i in reversed(range(n)):
            outs[i], up = step(acc[i], _index(xs, i))
            p = parents[i]
            if p >= 0:
                acc[p] = jax.tree.map(jnp.add, acc[p], up)
        return jax.tree.map(lambda *a: jnp.stack(a), *outs)

    slots = np.array([p if p >= 0 else n for p in parents], dtype=np.int32)
    buf = jax.tree.map(lambda z: jnp.zeros((n + 1,) + jnp.shape(z), jnp.result_type(z)), zero)

    def body(buf, inp):
        i, p, x = inp
        out, up = step(_index(buf, i), x)
        buf = jax.tree.map(lambda B, u: B.at[p].add(u), buf, up)
        return buf, out

    _, outs = jax.lax.scan(body, buf, (jnp.arange(n), jnp.asarray(slots), xs), reverse=True)
    return outs
