"""XLA's CPU compiler options for lie_opt's programs: compile time and run time of the Newton solve
program with XLA's defaults (or other options) and with ``lie_opt.compiler_options()``, side by side.

For each case: one lowered solve program, compiled twice in the same process (the order
alternates between cases, so neither option always pays one-time start-up costs), then the two
executables run interleaved ``--repeats`` times; min and median run times. The persistent
compilation cache is off.

    python benchmarks/bench_compile_options.py --out FILE.json [--cases two_link ...] [--repeats 30]
    python benchmarks/bench_compile_options.py --passes --out FILE.json [--repeats 15]

``--passes``: the per-state passes instead (first derivatives and the contracted Hessian,
jit(vmap) over 1024 random states of random_chain_7 and random_chain_28), the same way.
``--extra JSON``: instead of XLA's defaults, lie_opt's options plus these (e.g.
``'{"xla_disable_hlo_passes": "while-loop-invariant-code-motion"}'``), named "extra".
``--base JSON``: options added to lie_opt's on both sides (e.g. the test suite's
``'{"xla_backend_optimization_level": 0}'``); needs ``--extra``.
``--batch B``: the program of ``solve_batch`` over B boundary pairs (the case's start and goal
moved by seeded uniform draws of +-0.05 rad) instead of the solo solve.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ["LIE_OPT_NO_CACHE"] = "1"

from benchmarks import common  # noqa: E402

CASES = ("two_link", "closed_chain", "rower", "panda")


def _variants(extra: dict | None, base: dict | None = None) -> dict:
    """{"lie_opt": lie_opt's options (plus ``base``), other: XLA's defaults (None) or those plus
    ``extra``}."""
    import lie_opt

    base = dict(lie_opt.compiler_options() or {}, **base) if base else lie_opt.compiler_options()
    return {"lie_opt": base, "xla_defaults": None} if extra is None else \
        {"lie_opt": base, "extra": dict(base or {}, **extra)}


def measure(case: str, repeats: int, options_first: bool, extra: dict | None = None,
            batch: int | None = None, base: dict | None = None) -> dict:
    import jax
    import numpy as np

    import lie_opt

    cs = lie_opt.models.case_study(case)
    p = lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                 cs["num_control_points"], **cs["closed_kwargs"])
    if batch is None:
        args = (p, p.initial_guess())
        solve = lambda p, th: lie_opt.solve(p, "newton", init=th, throw=False, matmul_precision=None)
    else:
        rng = np.random.default_rng(0)
        args = tuple(np.asarray(x) + rng.uniform(-0.05, 0.05, (batch, p.num_coordinates))
                     for x in (cs["start"], cs["goal"]))
        solve = lambda s, g: lie_opt.solve_batch(p, s, g, method="newton", matmul_precision=None,
                                                 slots=None)  # the vmapped batch
    with jax.default_matmul_precision("float32"):
        lowered = jax.jit(solve).trace(*args).lower()
    variants = _variants(extra, base)
    other = next(k for k in variants if k != "lie_opt")
    order = ["lie_opt", other] if options_first else [other, "lie_opt"]
    compiled, row = {}, dict(case=case, batch=batch, compiled_first=order[0], options=variants)
    for name in order:
        t0 = time.perf_counter()
        compiled[name] = lowered.compile(variants[name]) if variants[name] else lowered.compile()
        row[f"compile_s_{name}"] = time.perf_counter() - t0
    results = {k: jax.block_until_ready(c(*args)) for k, c in compiled.items()}
    walls = common.time_alternating(compiled, args, repeats)
    for k, w in walls.items():
        row[f"run_min_s_{k}"] = min(w)
        row[f"run_median_s_{k}"] = float(np.median(w))
        row[f"iterations_{k}"] = int(np.max(results[k].iterations))
        row[f"cost_{k}"] = float(np.sum(results[k].cost))  # a batch: the members' sum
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
    walls = common.time_alternating(compiled, args, repeats)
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
    ap.add_argument("--extra", type=json.loads, default=None,
                    help="JSON options added to lie_opt's, set against lie_opt's (default: XLA's defaults)")
    ap.add_argument("--base", type=json.loads, default=None,
                    help="JSON options added to lie_opt's on both sides (needs --extra)")
    ap.add_argument("--batch", type=int, default=None, help="solve_batch over this many pairs")
    args = ap.parse_args(argv)
    common.setup_jax("cpu", "float64")
    if args.passes and (args.extra is not None or args.batch is not None):
        ap.error("--passes compares XLA's defaults with lie_opt's options only (no --extra, --batch)")
    if args.base is not None and args.extra is None:
        ap.error("--base needs --extra (it adds to both sides of that comparison)")
    if args.passes:
        common.write_json(args.out, dict(machine=common.machine(), command=" ".join(sys.argv),
                                         repeats=args.repeats, rows=measure_passes(args.repeats)))
        return 0
    rows = []
    for i, case in enumerate(args.cases):
        r = measure(case, args.repeats, options_first=i % 2 == 0, extra=args.extra, batch=args.batch,
                    base=args.base)
        rows.append(r)
        o = "xla_defaults" if args.extra is None else "extra"
        print(f"{case:13s} compile {r[f'compile_s_{o}']:6.2f} s ({o}) -> "
              f"{r['compile_s_lie_opt']:6.2f} s (lie_opt); run min/median "
              f"{r[f'run_min_s_{o}'] * 1e3:8.1f}/{r[f'run_median_s_{o}'] * 1e3:8.1f} ms -> "
              f"{r['run_min_s_lie_opt'] * 1e3:8.1f}/{r['run_median_s_lie_opt'] * 1e3:8.1f} ms; "
              f"iterations {r[f'iterations_{o}']}/{r['iterations_lie_opt']} "
              f"(compiled first: {r['compiled_first']})", flush=True)
    common.write_json(args.out, dict(machine=common.machine(), command=" ".join(sys.argv),
                                     repeats=args.repeats, rows=rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
