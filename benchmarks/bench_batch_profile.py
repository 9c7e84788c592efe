"""Where a batched Newton iteration spends its time, and the bound its arithmetic implies.

For each model and batch size B: the time of one whole ``solve_batch`` call divided by its
iterations (the slowest member's count: vmapped while-loops run until every member stops), set
against the time and XLA's FLOP/byte counts of the work one iteration cannot avoid, each
jit(vmap)-ed over B members: the cost, gradient and exact Hessian (``cost_grad_hessian``), one
line-search trial (``cost``) and the Newton direction's eigendecomposition (``eigh``).

    python benchmarks/bench_batch_profile.py --out FILE.json [--device cpu|gpu] [--dtype float64]
           [--models two_link random_chain_7] [--batch 256 4096] [--store benchmarks/results/models]
           [--nan-starts K] [--method newton|bfgs]

``--nan-starts K``: the first K members start from NaN (they stop at once with NON_FINITE), to
measure what stopped members cost the others.

"overhead" = iteration time / (evaluation + trial + eigh time): what the solver loop (line-search
while-loop under vmap, bookkeeping, history) adds to the arithmetic it needs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks import common  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    ap.add_argument("--models", nargs="+", default=["two_link", "random_chain_7"])
    ap.add_argument("--batch", nargs="+", type=int, default=[256])
    ap.add_argument("--max-iter", type=int, default=20)
    ap.add_argument("--store", default=None)
    ap.add_argument("--nan-starts", type=int, default=0)
    ap.add_argument("--method", choices=("newton", "bfgs"), default="newton")
    args = ap.parse_args(argv)
    jax = common.setup_jax(args.device, args.dtype)
    import jax.numpy as jnp
    import numpy as np

    import lie_opt

    store, rows = common.ModelStore(args.store), []
    gtol = 1e-8 if args.dtype == "float64" else 1e-4
    for name in args.models:
        prob = common.problem(store, name, 9)
        n, P = prob.num_coordinates, prob.num_params
        lim = np.pi if name == "two_link" else 0.5
        for B in args.batch:
            starts, goals = np.random.default_rng(1000 + B).uniform(-lim, lim, (2, B, n))
            starts[: args.nan_starts] = np.nan
            call = lambda: lie_opt.solve_batch(prob, starts, goals, method=args.method, max_iter=args.max_iter,
                                               gtol=gtol, slots=None)  # the vmapped batch
            t_solve = common.time_fn(call, repeats=3, budget_s=30.0, min_repeat_s=0.0)["run"]["median"]
            res = call()
            iters = int(np.max(np.asarray(res.iterations)))
            thetas = jnp.asarray(np.nan_to_num(np.asarray(res.params)))
            pieces = {
                "cost_grad_hessian": (jax.vmap(lambda th: prob.cost_grad_hessian(th)), thetas),
                "cost (one line-search trial)": (jax.vmap(prob.cost), thetas),
                "eigh (Newton direction)": (jax.vmap(jnp.linalg.eigh),
                                            jnp.broadcast_to(jnp.eye(P) + 0.1, (B, P, P))),
            }
            row = dict(model=name, n=n, params=P, batch=B, dtype=args.dtype, nan_starts=args.nan_starts, method=args.method, platform=jax.devices()[0].platform,
                       device=str(jax.devices()[0].device_kind), solve_s=t_solve, iterations_max=iters,
                       iteration_s=t_solve / max(iters, 1), pieces={})
            for label, (f, x) in pieces.items():
                compiled = jax.jit(f).lower(x).compile()
                cost = compiled.cost_analysis()
                cost = cost[0] if isinstance(cost, (list, tuple)) else cost
                t = common.time_fn(compiled, x, repeats=5, budget_s=10.0)["run"]["median"]
                row["pieces"][label] = dict(time_s=t, flops_per_member=float(cost.get("flops", np.nan)) / B,
                                            bytes_per_member=float(cost.get("bytes accessed", np.nan)) / B)
            need = sum(p["time_s"] for p in row["pieces"].values())
            row["overhead"] = row["iteration_s"] / need
            row["flops_per_member_iteration"] = sum(p["flops_per_member"] for p in row["pieces"].values())
            rows.append(row)
            print(f"{name} {args.method} B={B} ({args.nan_starts} NaN starts) {args.dtype}: solve {t_solve * 1e3:.1f} ms / {iters} iterations = "
                  f"{row['iteration_s'] * 1e3:.2f} ms per iteration; needed work "
                  + ", ".join(f"{k} {v['time_s'] * 1e3:.2f} ms ({v['flops_per_member']:.3g} FLOP/member)"
                              for k, v in row["pieces"].items())
                  + f"; loop overhead x{row['overhead']:.2f}", flush=True)
    common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(), rows=rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
