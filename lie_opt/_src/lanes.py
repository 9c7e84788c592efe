"""A per-state function over a batch as one elementwise program: every scalar of the state is
a lane, a vector over the batch (docs/batching.md).

:func:`fused_vmap` traces ``fn(model, *state)`` for one state, with the model's numbers as
constants, and evaluates that program one scalar at a time: each array becomes a numpy array of
its entries, each entry a constant or a lane of shape (batch,). Products with a constant zero
or one and sums with a zero vanish at trace time (the zeros of the joint screws, of the
ancestor masks and of the home frames), and what is left is straight-line elementwise code over
lanes, with no batched small matrix products. It runs as one XLA program of elementwise loops,
or, for GPUs, as Pallas kernels over blocks of states (each state's pass in registers as far as
they fit, a long pass cut into several kernels).

Folding ``0 * x`` and ``0 / x`` to 0 assumes finite values: a NaN or infinity in a state is not
carried into the outputs whose dependence on it was such a product or quotient.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax
from jax.extend import core as jcore

from .checks import check_count
from .model import Model
from .platforms import default_platform

__all__ = ["fused_vmap", "BACKENDS", "trace_state_program", "evaluate_lanes", "count_lane_ops"]

BACKENDS = ("auto", "xla", "pallas")
# "auto" where the arguments live on a GPU: Pallas kernels for lane programs of at most this many
# operations, the XLA program (whose elementwise loops XLA's GPU compiler fuses into kernels of
# its own) beyond. On one H200, float64, 65,536 states, the first derivatives at n = 7 (10,393
# operations) ran 2.60x the vmap's speed as the XLA program and 1.78x as Pallas kernels, side by
# side, the contracted Hessian (18,347) 3.3x as the XLA program; inverse dynamics (1,790-2,870)
# ran 1.8-3.1x as Pallas kernels and 2.3x as the XLA program in another call
# (benchmarks/results/gpu_forms_h200/). Counting the operations traces the lane program of one
# block (cached per input signature); where the XLA program is chosen, that trace is spent on
# the count alone, at trace time, in addition to the program's own.
AUTO_PALLAS_MAX_OPS = 4096

Entry = Any  # a numpy scalar (a constant) or an Array of shape (batch,) (a lane)


# ------------------------------------------------------------------------- one entry at a time
def _const(x: Entry) -> bool:
    return isinstance(x, (np.generic, int, float, bool))


def _py(x: Entry) -> Entry:
    """A constant as a Python scalar (weakly typed beside a lane); a lane unchanged."""
    return x.item() if isinstance(x, np.generic) else x


def _add(a: Entry, b: Entry) -> Entry:
    if _const(a) and _const(b):
        return a + b
    if _const(a) and a == 0:
        return b
    if _const(b) and b == 0:
        return a
    return _py(a) + _py(b)


def _sub(a: Entry, b: Entry) -> Entry:
    if _const(a) and _const(b):
        return a - b
    if _const(b) and b == 0:
        return a
    if _const(a) and a == 0:
        return -b
    return _py(a) - _py(b)


def _mul(a: Entry, b: Entry) -> Entry:
    if _const(a) and _const(b):
        return a * b
    if _const(b):
        a, b = b, a
    if _const(a):
        if a == 0:
            return a
        if a == 1:
            return b
        if a == -1:
            return -b
    return _py(a) * _py(b)


def _div(a: Entry, b: Entry) -> Entry:
    """lax.div: true division of floats, division rounded toward zero of integers."""
    integer = np.issubdtype(np.result_type(a), np.integer) and np.issubdtype(np.result_type(b), np.integer)
    if _const(a) and _const(b):
        if integer:
            return np.sign(a) * np.sign(b) * (np.abs(a) // np.abs(b))
        return a / b
    if _const(a) and a == 0:
        return a
    if _const(b) and b == 1:
        return a
    if integer:
        dt = (b if _const(a) else a).dtype
        return lax.div(*(jnp.asarray(x, dt) for x in (a, b)))
    return _py(a) / _py(b)


def _rem(a: Entry, b: Entry) -> Entry:
    """lax.rem: the remainder with the dividend's sign, as C's fmod."""
    if _const(a) and _const(b):
        return np.fmod(a, b)
    dt = (b if _const(a) else a).dtype
    return lax.rem(*(jnp.asarray(x, dt) for x in (a, b)))


def _unary(np_fn: Callable, jnp_fn: Callable) -> Callable:
    return lambda x: np_fn(x) if _const(x) else jnp_fn(x)


def _select(which: Entry, *cases: Entry, dtype) -> Entry:
    """lax.select_n as two-way selects (the form every backend lowers): cases[which]."""
    if _const(which):
        return cases[int(which)]
    if all(_const(c) for c in cases) and all(c == cases[0] for c in cases):
        return cases[0]
    full = [jnp.broadcast_to(jnp.asarray(_py(c), dtype), which.shape) if _const(c) else c.astype(dtype)
            for c in cases]
    if which.dtype == bool:
        return jnp.where(which, full[1], full[0])
    out = full[0]
    for k in range(1, len(full)):
        out = jnp.where(which == k, full[k], out)
    return out


def _compare(np_fn: Callable, jnp_fn: Callable) -> Callable:
    return lambda a, b: np_fn(a, b) if _const(a) and _const(b) else jnp_fn(_py(a), _py(b))


_ELEMENTWISE: dict[str, Callable] = {
    "add": _add,
    "add_any": _add,
    "sub": _sub,
    "mul": _mul,
    "div": _div,
    "neg": _unary(np.negative, jnp.negative),
    "sin": _unary(np.sin, jnp.sin),
    "cos": _unary(np.cos, jnp.cos),
    "exp": _unary(np.exp, jnp.exp),
    "sqrt": _unary(np.sqrt, jnp.sqrt),
    "abs": _unary(np.abs, jnp.abs),
    "max": _compare(np.maximum, jnp.maximum),
    "min": _compare(np.minimum, jnp.minimum),
    "eq": _compare(np.equal, jnp.equal),
    "ne": _compare(np.not_equal, jnp.not_equal),
    "lt": _compare(np.less, jnp.less),
    "le": _compare(np.less_equal, jnp.less_equal),
    "gt": _compare(np.greater, jnp.greater),
    "ge": _compare(np.greater_equal, jnp.greater_equal),
    "and": _compare(np.bitwise_and, jnp.bitwise_and),  # logical on bools, bitwise on ints
    "or": _compare(np.bitwise_or, jnp.bitwise_or),
    "xor": _compare(np.bitwise_xor, jnp.bitwise_xor),
    "not": _unary(np.invert, jnp.invert),
    "square": lambda x: _mul(x, x),
    "rsqrt": _unary(lambda x: 1 / np.sqrt(x), lax.rsqrt),
    "tan": _unary(np.tan, jnp.tan),
    "log": _unary(np.log, jnp.log),
    "sign": _unary(np.sign, jnp.sign),
    "pow": _compare(np.power, jnp.power),
    "rem": _rem,
    "copy": lambda x: x,
}


def _sum(terms: list[Entry], zero: Entry) -> Entry:
    """The sum of ``terms`` as a balanced tree of additions (constants folded first)."""
    consts = [t for t in terms if _const(t)]
    lanes = [t for t in terms if not _const(t)]
    c = sum(consts, zero)
    if c != 0 or not lanes:
        lanes.append(c)
    while len(lanes) > 1:
        lanes = [_add(lanes[i], lanes[i + 1]) if i + 1 < len(lanes) else lanes[i]
                 for i in range(0, len(lanes), 2)]
    return lanes[0]


# --------------------------------------------------------------------------- whole arrays
Entries = np.ndarray  # object array of entries, the shape of the variable it holds


def _cast(entries: Entries, dtype: np.dtype) -> Entries:
    """Every entry in the variable's ``dtype``: constants (so that folding rounds as the program
    would) and lanes."""
    out = np.empty(entries.shape, object)
    for idx, x in np.ndenumerate(entries):
        out[idx] = np.asarray(x, dtype)[()] if _const(x) else (x if x.dtype == dtype else x.astype(dtype))
    return out


def _from_value(value: Any, dtype: np.dtype | None = None) -> Entries:
    a = np.asarray(value) if dtype is None else np.asarray(value, dtype)
    out = np.empty(a.shape, object)
    for idx in np.ndindex(a.shape):
        out[idx] = a[idx]
    return out


def _entries(items: list[Entry], shape: tuple[int, ...]) -> Entries:
    out = np.empty(len(items), object)
    for i, x in enumerate(items):
        out[i] = x
    return out.reshape(shape)


def _map(fn: Callable, *arrays: Entries) -> Entries:
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    args = [np.broadcast_to(a, shape) for a in arrays]
    out = np.empty(shape, object)
    for idx in np.ndindex(shape):
        out[idx] = fn(*(a[idx] for a in args))
    return out


def _dot_general(lhs: Entries, rhs: Entries, dimension_numbers, zero: Entry) -> Entries:
    (lc, rc), (lb, rb) = dimension_numbers
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    L = lhs.transpose(list(lb) + lf + list(lc))
    R = rhs.transpose(list(rb) + rf + list(rc))
    bshape = L.shape[: len(lb)]
    lshape, rshape = L.shape[len(lb) : len(lb) + len(lf)], R.shape[len(rb) : len(rb) + len(rf)]
    K = math.prod(L.shape[len(lb) + len(lf) :])
    B, M, N = math.prod(bshape), math.prod(lshape), math.prod(rshape)
    L, R = L.reshape(B, M, K), R.reshape(B, N, K)
    out = np.empty((B, M, N), object)
    for b in range(B):
        for m in range(M):
            for n in range(N):
                out[b, m, n] = _sum([_mul(L[b, m, k], R[b, n, k]) for k in range(K)], zero)
    return out.reshape(bshape + lshape + rshape)


def _pad(x: Entries, value: Entry, config) -> Entries:
    for axis, (lo, hi, interior) in enumerate(config):
        lo, hi, interior = int(lo), int(hi), int(interior)
        parts = []
        for i in range(x.shape[axis]):
            parts.append(np.take(x, [i], axis))
            if interior and i + 1 < x.shape[axis]:
                parts.append(_filled(x, axis, interior, value))
        y = np.concatenate(parts, axis) if parts else np.take(x, [], axis)
        if lo < 0:
            y = np.take(y, range(-lo, y.shape[axis]), axis)
        elif lo:
            y = np.concatenate([_filled(y, axis, lo, value), y], axis)
        if hi < 0:
            y = np.take(y, range(0, y.shape[axis] + hi), axis)
        elif hi:
            y = np.concatenate([y, _filled(y, axis, hi, value)], axis)
        x = y
    return x


def _filled(like: Entries, axis: int, count: int, value: Entry) -> Entries:
    shape = list(like.shape)
    shape[axis] = count
    out = np.empty(shape, object)
    out.fill(value)
    return out


def _gather(x: Entries, indices: Entries, params: dict, out_aval) -> Entries:
    """``lax.gather`` with constant indices on entry arrays: the gather run on the entries'
    positions (1-based, 0 where an index falls outside, the fill of ``mode="fill"``), then the
    entries taken from those positions, the fill where none."""
    if not all(_const(i) for i in indices.flat):
        raise NotImplementedError("fused_vmap: gather with state-dependent indices has no lane form")
    idx = np.asarray(list(indices.flat), np.asarray(indices.flat[0]).dtype).reshape(indices.shape)
    with jax.ensure_compile_time_eval():
        run = lambda operand, **kw: np.asarray(
            lax.gather_p.bind(jnp.asarray(operand), jnp.asarray(idx), **dict(params, **kw)))
        pos = run(np.arange(1, x.size + 1).reshape(x.shape), fill_value=0)
        fill = run(np.zeros(x.shape, out_aval.dtype))  # what an index outside the operand reads
    flat = x.reshape(-1)
    out = np.empty(pos.shape, object)
    for k in np.ndindex(pos.shape):
        out[k] = flat[pos[k] - 1] if pos[k] else fill[k]
    return out


def _structural(name: str, params: dict, args: list[Entries], out_aval) -> Entries | None:
    """Shape-only primitives on entry arrays; None if ``name`` is not one of them."""
    x = args[0] if args else None
    if name == "broadcast_in_dim":
        shape, dims = params["shape"], params["broadcast_dimensions"]
        expanded = [1] * len(shape)
        for src, dst in enumerate(dims):
            expanded[dst] = x.shape[src]
        return np.broadcast_to(x.reshape(expanded), shape).copy()
    if name == "reshape":
        dims = params.get("dimensions")
        return (x if dims is None else x.transpose(dims)).reshape(params["new_sizes"])
    if name == "squeeze":
        return np.squeeze(x, axis=tuple(params["dimensions"]))
    if name == "transpose":
        return x.transpose(params["permutation"])
    if name == "rev":
        return np.flip(x, params["dimensions"]).copy()
    if name == "slice":
        strides = params["strides"] or (1,) * x.ndim
        return x[tuple(slice(s, e, k) for s, e, k in
                       zip(params["start_indices"], params["limit_indices"], strides))]
    if name == "concatenate":
        return np.concatenate(args, params["dimension"])
    if name == "stack":
        return np.stack(args, params["axis"])
    if name == "tile":
        return np.tile(x, params["reps"])
    if name == "pad":
        return _pad(x, args[1][()], params["padding_config"])
    if name == "iota":
        idx = np.indices(params["shape"])[params["dimension"]]
        return _from_value(idx, params["dtype"])
    if name == "dynamic_slice":
        starts = [args[k][()] for k in range(1, len(args))]
        if not all(_const(s) for s in starts):
            raise NotImplementedError("fused_vmap: dynamic_slice with state-dependent starts has no lane form")
        sizes = params["slice_sizes"]
        starts = [min(max(int(s), 0), d - z) for s, d, z in zip(starts, x.shape, sizes)]
        return x[tuple(slice(s, s + z) for s, z in zip(starts, sizes))]
    if name == "gather":
        return _gather(x, args[1], params, out_aval)
    if name == "cumsum":
        moved = np.moveaxis(x, params["axis"], 0)
        order = range(moved.shape[0] - 1, -1, -1) if params["reverse"] else range(moved.shape[0])
        out, acc = np.empty_like(moved), None
        for k in order:
            acc = moved[k, ...] if acc is None else _map(_add, acc, moved[k, ...])
            out[k, ...] = acc
        return np.moveaxis(out, 0, params["axis"])
    if name == "reduce_sum":
        axes = tuple(params["axes"])
        zero = np.zeros((), out_aval.dtype)[()]
        moved = np.moveaxis(x, axes, tuple(range(-len(axes), 0)))
        flat = moved.reshape(moved.shape[: moved.ndim - len(axes)] + (-1,))
        out = np.empty(flat.shape[:-1], object)
        for idx in np.ndindex(out.shape):
            out[idx] = _sum(list(flat[idx]), zero)
        return out
    return None


def _call_jaxpr(params: dict):
    for key in ("jaxpr", "call_jaxpr", "fun_jaxpr"):
        j = params.get(key)
        if j is not None:
            return (j.jaxpr, j.consts) if hasattr(j, "consts") else (j, ())
    return None


def _eval(jaxpr, consts: Sequence[Any], args: Sequence[Entries]) -> list[Entries]:
    env: dict = {}

    def read(v):
        if isinstance(v, jcore.Literal):
            return _from_value(v.val, v.aval.dtype)
        return env[v]

    for v, c in zip(jaxpr.constvars, consts):
        env[v] = _from_value(np.asarray(c))
    for v, a in zip(jaxpr.invars, args):
        env[v] = a
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        ins = [read(v) for v in eqn.invars]
        sub = _call_jaxpr(eqn.params)
        if sub is not None and name not in ("scan", "while", "cond"):
            outs = _eval(sub[0], sub[1], ins)
        else:
            outs = [_apply(name, eqn.params, ins, eqn.outvars[0].aval)]
        for v, o in zip(eqn.outvars, outs):
            env[v] = _cast(o, v.aval.dtype)
    return [read(v) for v in jaxpr.outvars]


def _apply(name: str, params: dict, ins: list[Entries], out_aval) -> Entries:
    out = _structural(name, params, ins, out_aval)
    if out is not None:
        return out
    zero = np.zeros((), out_aval.dtype)[()]
    if name == "dot_general":  # operands in the result's dtype (preferred_element_type)
        lhs, rhs = (_cast(x, out_aval.dtype) for x in ins[:2])
        return _dot_general(lhs, rhs, params["dimension_numbers"], zero)
    if name == "select_n":
        return _map(functools.partial(_select, dtype=out_aval.dtype), *ins)
    if name == "integer_pow":
        y = params["y"]
        return _map(lambda x: np.power(x, y) if _const(x) else lax.integer_pow(x, y), ins[0])
    if name == "convert_element_type":
        dt = params["new_dtype"]
        return _map(lambda x: np.asarray(x, dt)[()] if _const(x) else x.astype(dt), ins[0])
    fn = _ELEMENTWISE.get(name)
    if fn is None:
        raise NotImplementedError(f"fused_vmap: the primitive {name!r} has no lane form")
    return _map(fn, *ins)


# ---------------------------------------------------------------------------- programs
class StateProgram:
    """The traced program of one state: its jaxpr and constants, the per-state input shapes, and
    the outputs' pytree structure and abstract values."""

    def __init__(self, closed, in_shapes, out_tree, out_avals):
        self.jaxpr, self.consts = closed.jaxpr, closed.consts
        self.in_shapes = in_shapes
        self.out_tree = out_tree
        self.out_avals = out_avals


def trace_state_program(fn: Callable, model: Model, structs: Sequence[jax.ShapeDtypeStruct]) -> StateProgram:
    """``fn(model, *state)`` traced for one state with the model's arrays as constants.

    Raises a TypeError naming ``model`` if its arrays are traced (build it outside jit)."""
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(model)):
        raise TypeError("model: fused_vmap folds the model's numbers into the program; pass a "
                        "concrete model (built outside jit), not a traced one")
    model = model.replace(tree_walk="loop")
    closed, out_shape = jax.make_jaxpr(lambda *a: fn(model, *a), return_shape=True)(*structs)
    out_avals, out_tree = jax.tree.flatten(out_shape)
    return StateProgram(closed, [tuple(s.shape) for s in structs], out_tree, out_avals)


def evaluate_lanes(program: StateProgram, lanes: Sequence[Sequence[Entry]]) -> list[list[Entry]]:
    """The program on lanes: ``lanes[a]`` holds input a's entries (flattened, each a (batch,)
    lane); returns each output's entries, flattened, constants where they folded."""
    args = [_entries(list(l), shape) for l, shape in zip(lanes, program.in_shapes)]
    outs = _eval(program.jaxpr, program.consts, args)
    return [list(o.reshape(-1)) for o in outs]


def count_lane_ops(fn: Callable, model: Model, *structs: jax.ShapeDtypeStruct) -> int:
    """Elementwise operations on lanes that ``fn``'s program for one state leaves after folding
    and after dropping those no output depends on (as the compilers do).

    Args:
      fn, model: as for :func:`fused_vmap`; structs: one ``jax.ShapeDtypeStruct`` per state input.
    """
    if not all(isinstance(s, jax.ShapeDtypeStruct) for s in structs):
        raise TypeError(f"structs: expected one jax.ShapeDtypeStruct per state input, got {structs!r}")
    program = trace_state_program(fn, model, structs)
    lane_program = _lane_program(program, [s.dtype for s in structs], 1)
    return len(lane_program.eqns)


class _LaneProgram:
    """The program on lanes of one block as a flat list of elementwise equations: ``invars`` per
    input entry (input by input), ``eqns`` those some output depends on, in order, and
    ``outputs`` per output the entries, each a jaxpr variable or a constant."""

    def __init__(self, invars, eqns, outputs):
        self.invars, self.eqns, self.outputs = invars, eqns, outputs


def _lane_program(program: StateProgram, dtypes: Sequence[Any], block: int) -> _LaneProgram:
    """Traces :func:`evaluate_lanes` on (block,) lanes and drops the equations no output needs."""
    sizes = [math.prod(s) for s in program.in_shapes]
    found: list[list[Entry]] = []

    def lanes_only(*ls):
        found.extend(evaluate_lanes(program, ls))
        return [x for o in found for x in o if not _const(x)]

    closed = jax.make_jaxpr(lanes_only)(*[[jax.ShapeDtypeStruct((block,), d)] * k
                                          for d, k in zip(dtypes, sizes)])
    jaxpr = closed.jaxpr
    if jaxpr.constvars:
        raise NotImplementedError("fused_vmap: the lane program captured array constants")
    it = iter(jaxpr.outvars)
    outputs = [[x if _const(x) else next(it) for x in o] for o in found]
    live = {v for v in jaxpr.outvars if not isinstance(v, jcore.Literal)}
    eqns = []
    for eqn in reversed(jaxpr.eqns):
        if any(v in live for v in eqn.outvars):
            eqns.append(eqn)
            live.update(v for v in eqn.invars if not isinstance(v, jcore.Literal))
    return _LaneProgram(jaxpr.invars, eqns[::-1], outputs)


# -------------------------------------------------------------------------- the batch map
def _as_lane(x: Entry, size: int, dtype) -> Array:
    return jnp.full((size,), _py(x), dtype) if _const(x) else x.astype(dtype)


def _run_xla(program: StateProgram, flat_args: list[Array]) -> list[Array]:
    """Batch-last inputs (k_a, batch) -> batch-last outputs (m_o, batch), one XLA program."""
    size = flat_args[0].shape[1]
    outs = evaluate_lanes(program, [list(a) for a in flat_args])
    return [jnp.stack([_as_lane(x, size, av.dtype) for x in o]) if o else
            jnp.zeros((0, size), av.dtype) for o, av in zip(outs, program.out_avals)]


def _padded_rows(k: int) -> int:
    return 1 << max(0, (k - 1).bit_length())


def _run_pallas(program: StateProgram, lp: _LaneProgram, flat_args: list[Array], block: int,
                num_warps: int, kernel_ops: int, interpret: bool) -> list[Array]:
    """As :func:`_run_xla`, as Pallas kernels over blocks of ``block`` states: the lane program
    cut into consecutive pieces of at most ``kernel_ops`` operations, one kernel each, the
    values a later piece or the outputs need written, each as soon as it is computed, as
    (block,) rows of the piece's outputs (one per dtype; booleans, there and in the inputs, as
    int32), padded to a power-of-two number of rows (docs/batching.md §3). ``lp``: the program
    on lanes of one block."""
    from jax.experimental import pallas as pl

    size = flat_args[0].shape[1]
    nb = -(-size // block)
    pieces = [lp.eqns[i:i + kernel_ops] for i in range(0, len(lp.eqns), kernel_ops)]
    # where each variable lives: (source, row), the source ("in", input) or ("piece", piece, dtype)
    home: dict = {}
    k = 0
    for a, arg in enumerate(flat_args):
        for r in range(arg.shape[0]):
            home[lp.invars[k]] = (("in", a), r)
            k += 1
    later = {v for o in lp.outputs for v in o if not _const(v)}
    exports = []
    for p in reversed(range(len(pieces))):
        defined = [v for e in pieces[p] for v in e.outvars]
        exports.append([v for v in defined if v in later])
        later.update(v for e in pieces[p] for v in e.invars if not isinstance(v, jcore.Literal))
    exports = exports[::-1]
    stored = lambda v: np.dtype(np.int32) if v.aval.dtype == np.bool_ else v.aval.dtype  # no bool rows
    exports = [{d: [v for v in ex if stored(v) == d] for d in dict.fromkeys(map(stored, ex))}
               for ex in exports]
    for p, ex in enumerate(exports):
        home.update({v: (("piece", p, d), r) for d, vs in ex.items() for r, v in enumerate(vs)})

    pad = lambda x: jnp.pad(x, ((0, _padded_rows(max(x.shape[0], 1)) - x.shape[0]), (0, nb * block - size)))
    sources = {("in", a): pad(arg.astype(np.int32) if arg.dtype == np.bool_ else arg)
               for a, arg in enumerate(flat_args)}
    spec = lambda rows: pl.BlockSpec((rows, block), lambda b: (0, b))
    compiler_params = None if interpret else _triton_params(num_warps)
    for p, (eqns, ex) in enumerate(zip(pieces, exports)):
        own = {v for e in eqns for v in e.outvars}
        needs = list(dict.fromkeys(home[v][0] for e in eqns for v in e.invars
                                   if not isinstance(v, jcore.Literal) and v not in own))
        args = [sources[key] for key in needs]

        def kernel(*refs, eqns=eqns, ex=ex, needs=needs):
            slot = dict(zip(needs, refs))
            # each exported value is stored as soon as it is computed, so that it need not stay
            # in a register until the kernel's end
            store = {v: (out, r) for out, vs in zip(refs[len(needs):], ex.values())
                     for r, v in enumerate(vs)}
            env: dict = {}

            def read(v):
                if isinstance(v, jcore.Literal):
                    return v.val
                if v not in env:
                    key, r = home[v]
                    env[v] = slot[key][r, :].astype(v.aval.dtype)
                return env[v]

            for e in eqns:
                outs = e.primitive.bind(*[read(v) for v in e.invars], **e.params)
                for v, o in zip(e.outvars, outs if e.primitive.multiple_results else [outs]):
                    env[v] = o
                    if v in store:
                        out, r = store[v]
                        out[r, :] = o.astype(out.dtype)

        shapes = [(_padded_rows(len(vs)), d) for d, vs in ex.items()]
        results = pl.pallas_call(
            kernel, grid=(nb,), in_specs=[spec(a.shape[0]) for a in args],
            out_specs=[spec(r) for r, _ in shapes],
            out_shape=[jax.ShapeDtypeStruct((r, nb * block), d) for r, d in shapes],
            interpret=interpret, compiler_params=compiler_params,
        )(*args)
        sources.update({("piece", p, d): x for d, x in zip(ex, results)})

    def row(x, dtype):
        if _const(x):
            return jnp.full((size,), _py(x), dtype)
        key, r = home[x]
        return sources[key][r, :size].astype(dtype)

    return [jnp.stack([row(x, av.dtype) for x in o]) if o else jnp.zeros((0, size), av.dtype)
            for o, av in zip(lp.outputs, program.out_avals)]


def _platform(args: Sequence[Array]) -> str:
    """The platform the arguments live on: a concrete array's device, else that of JAX's default
    device (:func:`default_platform`; under jit, where arguments are traced)."""
    for a in args:
        if not isinstance(a, jax.core.Tracer) and hasattr(a, "devices"):
            return next(iter(a.devices())).platform
    return default_platform()


def _triton_params(num_warps: int):
    from jax.experimental.pallas import triton as plgpu

    return plgpu.CompilerParams(num_warps=num_warps, num_stages=1)


def fused_vmap(
    fn: Callable[..., Any],
    model: Model,
    *,
    backend: str = "auto",
    block: int = 128,
    num_warps: int = 4,
    kernel_ops: int = 1024,
    interpret: bool = False,
) -> Callable[..., Any]:
    """``jax.vmap(lambda *s: fn(model, *s))`` as one elementwise program over the batch.

    ``fn(model, *state)`` is a per-state function such as lie_opt's inverse dynamics, its first
    derivatives or the contracted Hessian: a program of elementwise, shape and small-matrix
    operations without loops, conditionals or factorizations (those raise NotImplementedError
    naming the primitive; forward dynamics, with its Cholesky factorization, is one). It is
    traced once per input shape with the model's numbers folded in (zeros of screws, frames and
    masks drop out) and evaluated entry by entry on lanes over the batch (docs/batching.md).

    Args:
      fn: ``fn(model, *state) -> pytree of arrays`` for one state.
      model: a concrete :class:`lie_opt.Model` (not traced: its numbers become constants).
      backend: "xla" (one XLA program of elementwise loops, any device), "pallas" (Triton
        kernels over blocks of ``block`` states, for GPUs) or "auto" ("pallas" where the
        arguments live on a GPU and the lane program has at most AUTO_PALLAS_MAX_OPS
        operations, else "xla"; docs/batching.md §3).
      block: states per Pallas program, a power of two.
      num_warps: warps per Pallas program.
      kernel_ops: the most lane operations per Pallas kernel: a longer program runs as several
        kernels in sequence, the values that cross a cut passing through memory (one Triton
        kernel's compile time grows faster than its length; docs/batching.md §3).
      interpret: run the Pallas kernel in JAX's interpreter (for checking it on a CPU).
    Returns:
      ``g(*batched_state)``: each argument with a leading batch axis (B, ...); the outputs of
      ``fn`` with a leading B axis, equal to the vmapped function's up to rounding. Jittable.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    block = check_count("block", block)
    if block & (block - 1):
        raise ValueError(f"block: expected a power of two, got {block}")
    num_warps = check_count("num_warps", num_warps)
    kernel_ops = check_count("kernel_ops", kernel_ops)
    if num_warps & (num_warps - 1):
        raise ValueError(f"num_warps: expected a power of two, got {num_warps}")
    if not callable(fn):
        raise TypeError(f"fn: expected a function fn(model, *state), got {type(fn).__name__}")
    if not isinstance(model, Model):
        raise TypeError(f"model: expected a lie_opt.Model, got {type(model).__name__}")

    @functools.lru_cache(maxsize=None)
    def program_for(signature):
        structs = [jax.ShapeDtypeStruct(s, d) for s, d in signature]
        return trace_state_program(fn, model, structs)

    @functools.lru_cache(maxsize=None)
    def lanes_for(signature):
        return _lane_program(program_for(signature), [d for _, d in signature], block)

    def batched(*args):
        if not args:
            raise ValueError("fused_vmap: expected at least one batched argument")
        try:
            args = [jnp.asarray(a) for a in args]
        except TypeError as e:
            raise TypeError(f"fused_vmap: every argument must be an array with a leading batch axis ({e})") from None
        sizes = {a.shape[0] if a.ndim else None for a in args}
        if len(sizes) != 1 or None in sizes:
            raise ValueError(f"fused_vmap: every argument needs the same leading batch axis, got "
                             f"shapes {[a.shape for a in args]}")
        (size,) = sizes
        if size == 0:
            raise ValueError("fused_vmap: the batch is empty (leading axis of size 0)")
        signature = tuple((a.shape[1:], a.dtype) for a in args)
        program = program_for(signature)
        flat = [a.reshape(size, -1).T for a in args]
        if backend == "pallas" or (backend == "auto" and _platform(args) == "gpu"
                                   and len(lanes_for(signature).eqns) <= AUTO_PALLAS_MAX_OPS):
            outs = _run_pallas(program, lanes_for(signature), flat, block, num_warps, kernel_ops,
                               interpret)
        else:
            outs = _run_xla(program, flat)
        leaves = [o.T.reshape((size,) + tuple(av.shape)) for o, av in zip(outs, program.out_avals)]
        return jax.tree.unflatten(program.out_tree, leaves)

    return batched
