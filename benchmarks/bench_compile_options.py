"""XLA's CPU compiler options for lie_opt's programs: compile time and run time of the Newton solve
program with XLA's defaults and with ``lie_opt.compiler_options()``, side by side.

For each case: one lowered solve program, compiled twice in the same process (the order
alternates between cases, so neither option always pays one-time start-up costs), then the two
executables run interleaved ``--repeats`` times; min and median run times. The persistent
compilation cache is off.

    python benchmarks/bench_compile_options.py --out FILE.json [--cases two_link ...] [--repeats 30]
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args(argv)
    common.setup_jax("cpu", "float64")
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
