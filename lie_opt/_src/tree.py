"""The one place that walks the kinematic tree.

``forward_walk`` visits links root-to-leaves, each seeing its parent's output;
``backward_walk`` visits leaves-to-root, each seeing the sum of what its children sent it.
Both run either as a static Python loop (fastest to run for small trees; XLA sees straight-line
code) or as a ``lax.scan`` over links (compile time independent of n), as the model's static
``tree_walk`` field says ("loop", "scan", or "auto": loop up to ``AUTO_SCAN_THRESHOLD`` links).
The scan runs over each segment of links (a run in which each link is the child of the one
before), carrying the previous link's output, or, for trees of many segments, over all links
with a buffer of their outputs indexed by parent.
"""

from __future__ import annotations

import functools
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
# links on and runs as fast; a CPU batch of 256 solves of a 7-link chain ran 1.5x slower with
# the buffered scan (benchmarks/results/tree_walk_cpu/), about as fast with the segment scans
# below (benchmarks/results/chain_scan_cpu/). "auto" keeps the loop, and one-off solves (the
# command line) ask for the scan.
AUTO_SCAN_THRESHOLD = 16
# The scan of a tree of at most SEGMENT_SCANS_MAX segments (runs of links each the child of the
# one before: one for a serial chain) is one scan per segment carrying the previous link's
# output, two links per step; over 1024 states on a CPU a chain's inverse dynamics runs 2x
# (n = 28) and 1.8x (n = 64) faster than with a buffer of every link's output indexed by
# parent, and compiles as fast (benchmarks/results/chain_scan_cpu/). Trees of more segments keep
# the buffer, whose compile time does not grow with the tree.
SEGMENT_SCANS_MAX = 8
SEGMENT_SCAN_UNROLL = 2


def uses_scan(model: "Model") -> bool:
    """Whether the model's walks are traced as ``lax.scan`` (else as an unrolled loop)."""
    mode, n = model.tree_walk, model.n
    return mode == "scan" or (mode == "auto" and n > AUTO_SCAN_THRESHOLD)


def _index(tree: PyTree, i) -> PyTree:
    return jax.tree.map(lambda a: a[i], tree)


def link_segments(parents) -> list[tuple[int, int]]:
    """The tree's links as maximal runs [s, e) in which each link's parent is the one before
    (one run for a serial chain; links are in topological order)."""
    starts = [i for i, p in enumerate(parents) if i == 0 or p != i - 1]
    return list(zip(starts, starts[1:] + [len(parents)]))


def _as_carry(value: PyTree, like: PyTree) -> PyTree:
    """``value`` in the dtypes of the step's output ``like``, so that a scan's carry (or buffer)
    keeps one type where the step promotes (a float32 model with float64 velocities)."""
    return jax.tree.map(lambda v, o: jnp.asarray(v, o.dtype), value, like)


def _stack(outs: list[PyTree]) -> PyTree:
    return jax.tree.map(lambda *a: jnp.concatenate(a), *outs)


def _forward_segments(segments, parents, step, base, xs) -> PyTree:
    """forward_walk as one scan per segment, carrying the previous link's output; a segment
    starts from its first link's parent's output (static: an earlier segment's)."""
    outs: list[PyTree] = []
    where: dict[int, tuple[int, int]] = {}  # link -> (segment, row)

    def body(prev, x):
        out = step(prev, x)
        return out, out

    for k, (s, e) in enumerate(segments):
        p = parents[s]
        start = base if p < 0 else _index(outs[where[p][0]], where[p][1])
        seg_xs = jax.tree.map(lambda a: a[s:e], xs)
        start = _as_carry(start, jax.eval_shape(step, start, _index(seg_xs, 0)))
        outs.append(jax.lax.scan(body, start, seg_xs, unroll=SEGMENT_SCAN_UNROLL)[1])
        where.update({i: (k, i - s) for i in range(s, e)})
    return _stack(outs)


def _backward_segments(segments, parents, step, zero, xs) -> PyTree:
    """backward_walk as one reverse scan per segment, leaves' segments first, carrying the next
    link's up value; a segment's final carry (its first link's up) is added to its parent's
    input, the children of other segments entering each link as a per-link addend."""
    ups: dict[int, list[PyTree]] = {}  # link -> up values of the segments it is the parent of
    outs: list[PyTree] = []

    def body(acc, x):
        return step(acc, x)[::-1]

    def body_with_branches(acc, inp):
        x, extra = inp
        return step(jax.tree.map(jnp.add, acc, extra), x)[::-1]

    for s, e in reversed(segments):
        seg_xs = jax.tree.map(lambda a: a[s:e], xs)
        zero = _as_carry(zero, jax.eval_shape(step, zero, _index(seg_xs, 0))[1])
        if any(i in ups for i in range(s, e)):
            sums = [functools.reduce(lambda a, b: jax.tree.map(jnp.add, a, b), ups[i], zero)
                    if i in ups else zero for i in range(s, e)]
            extra = jax.tree.map(lambda *a: jnp.stack(a), *sums)
            up, out = jax.lax.scan(body_with_branches, zero, (seg_xs, extra), reverse=True,
                                   unroll=SEGMENT_SCAN_UNROLL)
        else:
            up, out = jax.lax.scan(body, zero, seg_xs, reverse=True, unroll=SEGMENT_SCAN_UNROLL)
        outs.append(out)
        if parents[s] >= 0:
            ups.setdefault(parents[s], []).append(up)
    return _stack(outs[::-1])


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

    segments = link_segments(parents)
    if len(segments) <= SEGMENT_SCANS_MAX:
        return _forward_segments(segments, parents, step, base, xs)

    slots = np.array([p if p >= 0 else n for p in parents], dtype=np.int32)
    base = _as_carry(base, jax.eval_shape(step, base, _index(xs, 0)))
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
    the empty sum (zeros). Returns out stacked (n, ...) in link order."""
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

    segments = link_segments(parents)
    if len(segments) <= SEGMENT_SCANS_MAX:
        return _backward_segments(segments, parents, step, zero, xs)

    slots = np.array([p if p >= 0 else n for p in parents], dtype=np.int32)
    zero = _as_carry(zero, jax.eval_shape(step, zero, _index(xs, 0))[1])
    buf = jax.tree.map(lambda z: jnp.zeros((n + 1,) + jnp.shape(z), jnp.result_type(z)), zero)

    def body(buf, inp):
        i, p, x = inp
        out, up = step(_index(buf, i), x)
        buf = jax.tree.map(lambda B, u: B.at[p].add(u), buf, up)
        return buf, out

    _, outs = jax.lax.scan(body, buf, (jnp.arange(n), jnp.asarray(slots), xs), reverse=True)
    return outs
