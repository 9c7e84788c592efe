"""XLA's CPU compiler options for lie_opt's programs: compile time and run time of the Newton solve
program with XLA's defaults and with ``lie_opt.compiler_options()``, side by side.

For each case: one lowered solve program, compiled twice in the same process (the order
alternates between cases, so neither option always pays one-time start-up costs), then the two
executables run interleaved ``--repeats`` times; min and median run times. The persistent
compilation cache is off.

    python benchmarks/bench_compile_options.py --out FILE.json [--cases two_link ...] [--repeats 30]
    python benchmarks/bench_compile_options.py --passes --out FILE.json [--repeats 15]

``--passes``: the per-state passes instead (first derivatives and the contracted Hessian,
jit(vmap) over 1024 random states of random_chain_7 and random_chain_28), the same way.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ["LIE_OPT_NO_CACHE"] = "1"

from benchmarks import common  # noqa: E402

CASES = ("two_link", "closed_chain", "rower", "panda")


def measure(case: str, repeats: int, options_first: bool) -> dict:
    import jax
    import numpy as np

    import lie_opt

    cs = lie_opt.models.case_study(case)
    p = lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                 cs["num_control_points"], **cs["closed_kwargs"])
    theta = p.initial_guess()
    solve = lambda p, th: lie_opt.solve(p, "newton", init=th, throw=False, matmul_precision=None)
    with jax.default_matmul_precision("float32"):
        lowered = jax.jit(solve).trace(p, theta).lower()
    variants = {"xla_defaults": None, "lie_opt": lie_opt.compiler_options()}
    order = ["lie_opt", "xla_defaults"] if options_first else ["xla_defaults", "lie_opt"]
    compiled, row = {}, dict(case=case, compiled_first=order[0], options=variants["lie_opt"])
    for name in order:
        t0 = time.perf_counter()
        compiled[name] = lowered.compile(variants[name]) if variants[name] else lowered.compile()
        row[f"compile_s_{name}"] = time.perf_counter() - t0
    results = {k: jax.block_until_ready(c(p, theta)) for k, c in compiled.items()}
    walls = {k: [] for k in compiled}
    for _ in range(repeats):
        for k, c in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(p, theta))
            walls[k].append(time.perf_counter() - t0)
    for k, w in walls.items():
        row[f"run_min_s_{k}"] = min(w)
        row[f"run_median_s_{k}"] = float(np.median(w))
        row[f"iterations_{k}"] = int(results[k].iterations)
        row[f"cost_{k}"] = float(results[k].cost)
    return row


def _side_by_side(fn, args, repeats: int) -> dict:
    """Compile ``jit(fn)`` both ways (lie_opt's options first) and time the two interleaved."""
    import jax

    import lie_opt

    lowered = jax.jit(fn).trace(*args).lower()
    compiled, row = {}, {}
    for name, options in (("lie_opt", lie_opt.compiler_options()), ("xla_defaults", None)):
        t0 = time.perf_counter()
        compiled[name] = lowered.compile(options) if options else lowered.compile()
        row[f"compile_s_{name}"] = time.perf_counter() - t0
        jax.block_until_ready(compiled[name](*args))
    walls = {k: [] for k in compiled}
    for _ in range(repeats):
        for k, c in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(*args))
            walls[k].append(time.perf_counter() - t0)
    for k, w in walls.items():
        row[f"run_min_s_{k}"] = min(w)
    return row


def measure_passes(repeats: int, batch: int = 1024) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import lie_opt

    rows = []
    for n in (7, 28):
        m = common.build(f"random_chain_{n}")
        rng = np.random.default_rng(0)
        q, qd, qdd, lam = (jnp.asarray(rng.normal(size=(batch, n))) for _ in range(4))
        passes = {
            "first_derivatives": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_derivatives(m, q, qd, qdd),
            "contracted_hessian": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_contracted_hessian(m, q, qd, qdd, lam),
        }
        for name, f in passes.items():
            row = dict(model=f"random_chain_{n}", pass_=name, batch=batch,
                       **_side_by_side(jax.vmap(f), (q, qd, qdd, lam), repeats))
            rows.append(row)
            print(f"random_chain_{n:<3d} {name:18s} compile {row['compile_s_xla_defaults']:5.2f} -> "
                  f"{row['compile_s_lie_opt']:5.2f} s; per state {row['run_min_s_xla_defaults'] / batch * 1e6:8.2f} -> "
                  f"{row['run_min_s_lie_opt'] / batch * 1e6:8.2f} us (XLA defaults -> lie_opt)", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--passes", action="store_true", help="the per-state passes instead of the cases")
    args = ap.parse_args(argv)
    common.setup_jax("cpu", "float64")
    if args.passes:
        common.write_json(args.out, dict(machine=common.machine(), command=" ".join(sys.argv),
                                         repeats=args.repeats, rows=measure_passes(args.repeats)))
        return 0
    rows = []
    for i, case in enumerate(args.cases):
        r = measure(case, args.repeats, options_first=i % 2 == 0)
        rows.append(r)
        print(f"{case:13s} compile {r['compile_s_xla_defaults']:6.2f} s (XLA defaults) -> "
              f"{r['compile_s_lie_opt']:6.2f} s (lie_opt); run min/median "
              f"{r['run_min_s_xla_defaults'] * 1e3:8.1f}/{r['run_median_s_xla_defaults'] * 1e3:8.1f} ms -> "
              f"{r['run_min_s_lie_opt'] * 1e3:8.1f}/{r['run_median_s_lie_opt'] * 1e3:8.1f} ms; "
              f"iterations {r['iterations_xla_defaults']}/{r['iterations_lie_opt']} "
              f"(compiled first: {r['compiled_first']})", flush=True)
    common.write_json(args.out, dict(machine=common.machine(), command=" ".join(sys.argv),
                                     repeats=args.repeats, rows=rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
