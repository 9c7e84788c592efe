"""Tracing and lowering: the Python-side cost of a program before XLA sees it, for the Newton
solve of each case and for ``jax.grad`` of its optimal cost with respect to the problem (the
solve, then the implicit-function derivative at the optimum), in fresh processes.

    python benchmarks/bench_trace.py [--cases two_link closed_chain rower panda] [--baseline DIR]
                                     [--rounds R] [--out FILE.json]

``--baseline DIR``: a checkout of another version of lie_opt (e.g. ``git worktree add DIR REV``)
measured the same way, the versions alternating within each round; the summary gives each
version's min and max over the rounds. Nothing is compiled; the persistent caches are off.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

CASES = ("two_link", "closed_chain", "rower", "panda")


def child(case: str) -> dict:
    """Trace and lower times (s) and StableHLO lines of the two programs, in this process."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import lie_opt

    cs = lie_opt.models.case_study(case)
    problem = lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                       cs["num_control_points"], **cs["closed_kwargs"])
    effort = lambda p: lie_opt.solve(p, "newton", throw=False).cost
    out = {}
    for name, fn in (("solve", effort), ("grad", jax.grad(effort))):
        t0 = time.perf_counter()
        traced = jax.jit(fn).trace(problem)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        out[name] = dict(trace_s=t1 - t0, lower_s=t2 - t1, stablehlo_lines=lowered.as_text().count("\n"))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--baseline", default=None)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child)))
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from benchmarks import common

    here = str(Path(__file__).resolve().parent.parent)
    versions = [("this", here)] + ([("baseline", str(Path(args.baseline).resolve()))] if args.baseline else [])
    env = dict(os.environ, LIE_OPT_NO_CACHE="1")
    rows = []
    for case in args.cases:
        row = dict(case=case)
        for _ in range(args.rounds):
            for label, path in versions:
                p = subprocess.run([sys.executable, __file__, "--child", case], env=dict(env, PYTHONPATH=path),
                                   capture_output=True, text=True, cwd=path, check=True)
                row.setdefault(label, []).append(json.loads(p.stdout.strip().splitlines()[-1]))
        rows.append(row)
        for label, _ in versions:
            for prog in ("solve", "grad"):
                runs = [r[prog] for r in row[label]]
                span = lambda k: f"{min(r[k] for r in runs):.2f}-{max(r[k] for r in runs):.2f} s"
                print(f"{case:13s} {label:8s} {prog:5s}: trace {span('trace_s')}, lower {span('lower_s')}, "
                      f"{runs[0]['stablehlo_lines']} lines", flush=True)
    if args.out:
        common.write_json(args.out, dict(command=" ".join(sys.argv), machine=common.machine(),
                                         baseline=args.baseline, rows=rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
