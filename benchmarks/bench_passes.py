"""States per second of the per-state passes (inverse dynamics, first derivatives, contracted
Hessian, full second-derivative tensor) at a large batch, with XLA's own count of FLOPs and bytes
per state, so that each rate can be set against the device's FLOP and memory-bandwidth limits.

    python benchmarks/bench_passes.py --out FILE.json [--device cpu|gpu] [--dtype float64|float32]
           [--batch 65536] [--models random_chain_2 random_chain_7 ...] [--store benchmarks/results/models]
           [--walk auto|loop|scan] [--chunk K] [--passes id first contracted full] [--cost-only]
           [--fused xla|pallas] [--block 128] [--num-warps 4] [--kernel-ops 1024]

Each pass is jit(vmap(pass)) over ``batch`` random states (|q|, |qd|, |qdd| <= 1); time is the
median of repeated calls after compilation; FLOPs and bytes come from the compiled program's
``cost_analysis()`` divided by the batch (XLA's estimate: elementwise ops count one FLOP each,
bytes are every operand's and result's size, so fused intermediates do not count).

``--cost-only``: compile and count, no timing (nor ``--chunk``): with ``--walk loop`` the counts
of the models that walk their links with ``lax.scan`` (whose body XLA counts once) cover every
link. XLA's counts depend on the compiled program, the batch included: count at the batch you
time.

``--chunk K``: each pass also as ``jax.lax.map(pass, states, batch_size=K)`` (vmap over chunks of
K states, one chunk after another), the two programs timed side by side, their calls
alternating (min and median of 7 each); the row records both and the largest difference of their
outputs relative to the largest output. On a CPU, chunks small enough for the cache keep each
operation's intermediates there instead of in memory.

``--fused BACKEND``: each pass also as ``lie_opt.fused_vmap(pass, model, backend=BACKEND)`` (the
per-state program evaluated entry by entry over the batch: Pallas kernels on a GPU, or one XLA
program of elementwise loops), timed side by side with the vmap in the same way, with its compile
time, the number of elementwise operations per state left after folding (``lane_ops``) and the
outputs' largest difference relative to the largest output.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks import common  # noqa: E402

PASSES = ("id", "first", "contracted", "full")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--models", nargs="+", default=["random_chain_2", "random_chain_7", "random_chain_14",
                                                     "random_chain_28", "random_chain_64"])
    ap.add_argument("--store", default=None, help="an export-models folder (machines without mujoco)")
    ap.add_argument("--walk", choices=("auto", "loop", "scan"), default="auto",
                    help="the models' tree_walk (default: each model's own, 'auto')")
    ap.add_argument("--chunk", type=int, default=None,
                    help="also time each pass mapped over chunks of this many states")
    ap.add_argument("--fused", choices=("xla", "pallas"), default=None,
                    help="also time each pass as lie_opt.fused_vmap with this backend")
    ap.add_argument("--block", type=int, default=128, help="states per Pallas program (--fused pallas)")
    ap.add_argument("--kernel-ops", type=int, default=1024,
                    help="the most lane operations per Pallas kernel (--fused pallas)")
    ap.add_argument("--num-warps", type=int, default=4, help="warps per Pallas program (--fused pallas)")
    ap.add_argument("--cost-only", action="store_true", help="compile and count FLOPs and bytes, no timing")
    ap.add_argument("--passes", nargs="+", choices=PASSES, default=list(PASSES[:3]),
                    help="which passes to run (default: all but the full tensor, whose memory is "
                         "n (3n)^2 numbers per state)")
    args = ap.parse_args(argv)
    if args.chunk and args.fused:
        ap.error("--chunk and --fused: give one (each records its own side-by-side vmap times)")
    jax = common.setup_jax(args.device, args.dtype)
    import jax.numpy as jnp
    import numpy as np

    import lie_opt

    store = common.ModelStore(args.store)
    rows = []
    for name in args.models:
        model = store.get(name)
        model = model if args.walk == "auto" else model.replace(tree_walk=args.walk)
        n = model.n
        passes = {name: functools.partial(pass_fn(name), model) for name in args.passes}
        X = [jnp.asarray(a) for a in np.random.default_rng(0).uniform(-1, 1, (4, args.batch, n))]
        for quantity in args.passes:
            f = jax.jit(jax.vmap(passes[quantity]))
            t0 = time.perf_counter()
            try:
                compiled = f.lower(*X).compile()
                compile_s = time.perf_counter() - t0
                t = None if args.cost_only else common.time_fn(compiled, *X, repeats=7, budget_s=20.0)
            except jax.errors.JaxRuntimeError as e:  # e.g. out of device memory at this batch
                rows.append(dict(model=name, n=n, quantity=quantity, batch=args.batch, dtype=args.dtype,
                                 error=str(e).splitlines()[0][:300]))
                print(f"{name:16s} {quantity:10s} {args.dtype} B={args.batch}: skipped ({rows[-1]['error']})")
                common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(), rows=rows))
                continue
            cost = compiled.cost_analysis()
            cost = cost[0] if isinstance(cost, (list, tuple)) else cost
            flops = float(cost.get("flops", float("nan"))) / args.batch
            nbytes = float(cost.get("bytes accessed", float("nan"))) / args.batch
            row = dict(model=name, n=n, quantity=quantity, batch=args.batch, dtype=args.dtype, walk=args.walk,
                       platform=jax.devices()[0].platform, device=str(jax.devices()[0].device_kind),
                       compile_s=round(compile_s, 2), flops_per_state=flops, bytes_per_state=nbytes)
            if t is None:
                rows.append(row)
                print(f"{name:16s} {quantity:10s} {args.dtype} walk {args.walk}: {flops:.3g} FLOP and "
                      f"{nbytes:.3g} B per state (compile {compile_s:.1f} s)", flush=True)
                common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(), rows=rows))
                continue
            sec = t["run"]["median"]
            row.update(time_per_call_s=sec, states_per_s=args.batch / sec,
                       achieved_gflops=flops * args.batch / sec / 1e9, achieved_gbytes_s=nbytes * args.batch / sec / 1e9)
            if args.chunk:
                row.update(chunk=args.chunk, **_side_by_side(
                    jax, "chunked", common.chunked(passes[quantity], args.chunk), compiled, X))
                _print_side_by_side(name, quantity, f"chunks of {args.chunk}", "chunked", row, args.batch)
            if args.fused:
                g = jax.jit(lie_opt.fused_vmap(pass_fn(quantity), model, backend=args.fused,
                                               block=args.block, num_warps=args.num_warps,
                                               kernel_ops=args.kernel_ops))
                ops = lie_opt.count_lane_ops(pass_fn(quantity), model, *[jax.ShapeDtypeStruct((n,), X[0].dtype)] * 4)
                row.update(fused=args.fused, block=args.block, num_warps=args.num_warps, kernel_ops=args.kernel_ops, lane_ops=ops,
                           **_side_by_side(jax, "fused", g, compiled, X))
                row["fused_states_per_s"] = args.batch / row["fused_median_s"]
                _print_side_by_side(name, quantity, f"fused ({args.fused}, {ops} ops)", "fused", row, args.batch)
            rows.append(row)
            print(f"{name:16s} {quantity:10s} {args.dtype} B={args.batch}: {args.batch / sec:.3e} states/s, "
                  f"{flops:.3g} FLOP and {nbytes:.3g} B per state -> {row['achieved_gflops']:.1f} GFLOP/s, "
                  f"{row['achieved_gbytes_s']:.1f} GB/s (compile {compile_s:.1f} s)", flush=True)
            common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(), rows=rows))
    return 0


def pass_fn(quantity: str):
    """The pass ``quantity`` as fn(model, q, qd, qdd, lam) for one state (lam unused but by the
    contracted Hessian); imports lie_opt after setup_jax has picked the backend."""
    import lie_opt

    return {
        "id": lambda model, q, qd, qdd, lam: lie_opt.inverse_dynamics(model, q, qd, qdd),
        "first": lambda model, q, qd, qdd, lam: lie_opt.inverse_dynamics_derivatives(model, q, qd, qdd),
        "contracted": lambda model, q, qd, qdd, lam: lie_opt.inverse_dynamics_contracted_hessian(
            model, q, qd, qdd, lam),
        "full": lambda model, q, qd, qdd, lam: lie_opt.inverse_dynamics_second_derivatives(model, q, qd, qdd),
    }[quantity]


def _side_by_side(jax, key: str, other, vmapped, X) -> dict:
    """The jit function ``other`` compiled and timed side by side with the compiled vmap
    ``vmapped`` (calls alternating, 7 each), and the outputs' largest difference relative to the
    largest output: {key}_compile_s, {key}_relative_difference, {vmap,key}_{min,median}_s."""
    import numpy as np

    t0 = time.perf_counter()
    other = other.lower(*X).compile()
    compile_s = time.perf_counter() - t0
    ref, got = (jax.tree.leaves(jax.block_until_ready(c(*X))) for c in (vmapped, other))
    scale = max(float(np.max(np.abs(r))) for r in ref)
    diff = max(float(np.max(np.abs(np.asarray(r) - np.asarray(g)))) for r, g in zip(ref, got))
    walls = {"vmap": [], key: []}
    for _ in range(7):
        for k, c in (("vmap", vmapped), (key, other)):
            t0 = time.perf_counter()
            jax.block_until_ready(c(*X))
            walls[k].append(time.perf_counter() - t0)
    out = {f"{key}_compile_s": round(compile_s, 2), f"{key}_relative_difference": diff / scale}
    for k, w in walls.items():
        out[f"{k}_min_s"], out[f"{k}_median_s"] = min(w), float(np.median(w))
    return out


def _print_side_by_side(name: str, quantity: str, what: str, key: str, row: dict, batch: int) -> None:
    print(f"{name:16s} {quantity:10s} {what}: per state {row['vmap_min_s'] / batch * 1e6:.3g} us (vmap) -> "
          f"{row[key + '_min_s'] / batch * 1e6:.3g} us, compile {row[key + '_compile_s']:.1f} s, relative "
          f"difference {row[key + '_relative_difference']:.1e}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
