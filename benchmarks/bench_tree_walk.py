"""The tree walk's two tracings side by side: a Newton solve's program traced with the walks
unrolled (``tree_walk="loop"``) and as ``lax.scan`` (``"scan"``), its compile time and warm run
time, on the case studies, the Franka Panda and random chains. The data behind the command
line's scanned walks beyond 5 links (``lie_opt._src.cli.SCAN_BEYOND``).

    python benchmarks/bench_tree_walk.py [--cases two_link random_chain_4 ...] [--rounds 2]
                                         [--device cpu|gpu] [--out FILE.json]

Each (case, walk) pair is compiled ``--rounds`` times in alternation (loop, scan, loop, scan,
...) in one process with no compilation cache, so both walks see the same machine load; the
solve is the one :func:`lie_opt.solve` runs (default options, lie_opt's compiler options), timed
warm as the best of five calls.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks import common  # noqa: E402

CASES = ("two_link", "random_chain_4", "closed_chain", "random_chain_7", "panda", "rower", "random_chain_14")


def _problem(store, case: str, walk: str):
    import lie_opt

    if case.startswith("random_chain"):
        base = common.problem(store, case, 9)
        return lie_opt.MinEffortProblem(base.dynamics.model.replace(tree_walk=walk), base.start, base.goal,
                                        base.duration, 9)
    cs = lie_opt.models.case_study(case)
    return lie_opt.MinEffortProblem(cs["model"].replace(tree_walk=walk), cs["start"], cs["goal"], cs["duration"],
                                    cs["num_control_points"], **cs["closed_kwargs"])


def measure(store, case: str, walk: str) -> dict:
    """Trace, lower and compile one Newton solve program; its warm run time and result."""
    import jax
    import numpy as np

    import lie_opt

    problem = _problem(store, case, walk)
    theta0 = problem.initial_guess()

    def newton(p, theta):
        return lie_opt.solve(p, "newton", init=theta, throw=False, matmul_precision=None)

    with jax.default_matmul_precision("float32"):
        t0 = time.perf_counter()
        lowered = jax.jit(newton).lower(problem, theta0)
        trace_lower_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        compiled = lowered.compile(lie_opt.compiler_options())
        compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(problem, theta0))
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(problem, theta0))
        runs.append(time.perf_counter() - t0)
    return dict(case=case, walk=walk, n=problem.dynamics.model.n, trace_lower_s=trace_lower_s, compile_s=compile_s,
                run_s=min(runs), status=int(out.status), iterations=int(out.iterations), cost=float(out.cost),
                stablehlo_lines=lowered.as_text().count("\n"), params=int(np.size(theta0)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--store", default=None, help="an export-models folder (machines without mujoco)")
    ap.add_argument("--out", default=None, type=Path)
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds: must be >= 1")
    jax = common.setup_jax(args.device, "float64")
    store = common.ModelStore(args.store)
    rows = []
    for case in args.cases:
        for r in range(args.rounds):
            for walk in ("loop", "scan"):
                row = dict(measure(store, case, walk), round=r, platform=jax.devices()[0].platform)
                rows.append(row)
                print(f"{case:16s} n={row['n']:2d} {walk:4s} round {r}: trace+lower {row['trace_lower_s']:5.2f} s, "
                      f"compile {row['compile_s']:6.2f} s, run {row['run_s'] * 1e3:8.2f} ms, "
                      f"{row['iterations']} iterations, status {row['status']}, cost {row['cost']:.12g}", flush=True)
        best = {w: min((x for x in rows if x["case"] == case and x["walk"] == w), key=lambda x: x["compile_s"])
                for w in ("loop", "scan")}
        runs = {w: min(x["run_s"] for x in rows if x["case"] == case and x["walk"] == w) for w in ("loop", "scan")}
        print(f"{case:16s} scan / loop: compile x{best['scan']['compile_s'] / best['loop']['compile_s']:.2f}, "
              f"run x{runs['scan'] / runs['loop']:.2f}", flush=True)
    if args.out:
        common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(), rows=rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
