"""States per second of the per-state passes (inverse dynamics, first derivatives, contracted
Hessian, full second-derivative tensor) at a large batch, with XLA's own count of FLOPs and bytes
per state, so that each rate can be set against the device's FLOP and memory-bandwidth limits.

    python benchmarks/bench_passes.py --out FILE.json [--device cpu|gpu] [--dtype float64|float32]
           [--batch 65536] [--models random_chain_2 random_chain_7 ...] [--store benchmarks/results/models]
           [--walk auto|loop|scan] [--chunk K] [--passes id first contracted full] [--cost-only]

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
"""

from __future__ import annotations

import argparse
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
    ap.add_argument("--cost-only", action="store_true", help="compile and count FLOPs and bytes, no timing")
    ap.add_argument("--passes", nargs="+", choices=PASSES, default=list(PASSES[:3]),
                    help="which passes to run (default: all but the full tensor, whose memory is "
                         "n (3n)^2 numbers per state)")
    args = ap.parse_args(argv)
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
        fns = {
            "id": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics(model, q, qd, qdd),
            "first": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_derivatives(model, q, qd, qdd),
            "contracted": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_contracted_hessian(model, q, qd, qdd, lam),
            "full": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_second_derivatives(model, q, qd, qdd),
        }
        X = [jnp.asarray(a) for a in np.random.default_rng(0).uniform(-1, 1, (4, args.batch, n))]
        for quantity in args.passes:
            f = jax.jit(jax.vmap(fns[quantity]))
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
                row.update(_chunked(jax, fns[quantity], compiled, X, args.chunk))
                print(f"{name:16s} {quantity:10s} chunks of {args.chunk}: per state "
                      f"{row['vmap_min_s'] / args.batch * 1e6:.2f} us (vmap) -> "
                      f"{row['chunked_min_s'] / args.batch * 1e6:.2f} us, compile "
                      f"{row['chunked_compile_s']:.1f} s, relative difference "
                      f"{row['chunked_relative_difference']:.1e}", flush=True)
            rows.append(row)
            print(f"{name:16s} {quantity:10s} {args.dtype} B={args.batch}: {args.batch / sec:.3e} states/s, "
                  f"{flops:.3g} FLOP and {nbytes:.3g} B per state -> {row['achieved_gflops']:.1f} GFLOP/s, "
                  f"{row['achieved_gbytes_s']:.1f} GB/s (compile {compile_s:.1f} s)", flush=True)
            common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(), rows=rows))
    return 0


def _chunked(jax, fn, vmapped, X, chunk: int) -> dict:
    """``fn`` mapped over chunks of ``chunk`` states, compiled and timed side by side with the
    compiled vmap ``vmapped`` (calls alternating), and the outputs' largest difference."""
    import numpy as np

    t0 = time.perf_counter()
    mapped = common.chunked(fn, chunk).lower(*X).compile()
    compile_s = time.perf_counter() - t0
    ref, got = (jax.tree.leaves(jax.block_until_ready(c(*X))) for c in (vmapped, mapped))
    scale = max(float(np.max(np.abs(r))) for r in ref)
    diff = max(float(np.max(np.abs(np.asarray(r) - np.asarray(g)))) for r, g in zip(ref, got))
    walls = {"vmap": [], "chunked": []}
    for _ in range(7):
        for key, c in (("vmap", vmapped), ("chunked", mapped)):
            t0 = time.perf_counter()
            jax.block_until_ready(c(*X))
            walls[key].append(time.perf_counter() - t0)
    out = dict(chunk=chunk, chunked_compile_s=round(compile_s, 2), chunked_relative_difference=diff / scale)
    for key, w in walls.items():
        out[f"{key}_min_s"], out[f"{key}_median_s"] = min(w), float(np.median(w))
    return out


if __name__ == "__main__":
    sys.exit(main())
