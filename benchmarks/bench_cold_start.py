"""Cold start: what a user waits for before the first solve, and on the second run.

For each case (the three case studies and the Franka Panda from example-robot-data), in fresh
processes: the Newton solve's trace, lower and compile times, its StableHLO size, the first and
a warm solve, once with an empty persistent compilation cache ("cold") and once more with the
cache the first process left ("again"); then the whole command ``lie-opt run CASE --method
newton --no-figures`` cold and again (case studies only).

    python benchmarks/bench_cold_start.py [--cases two_link closed_chain rower panda]
                                          [--baseline DIR] [--out FILE.json]

``--baseline DIR``: a checkout of another version of lie_opt (e.g. ``git worktree add DIR REV``)
whose command is timed the same way in the same run, side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = ("two_link", "closed_chain", "rower", "panda")


def _problem(case: str):
    import lie_opt

    cs = lie_opt.models.case_study(case)
    return lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                    cs["num_control_points"], **cs["closed_kwargs"])


def child(case: str) -> dict:
    """Stage times of one Newton solve in this process (the cache is set by the parent)."""
    t0 = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    import lie_opt

    if os.environ.get("LIE_OPT_CACHE_DIR"):
        lie_opt.enable_compilation_cache()
    out = dict(import_s=time.perf_counter() - t0)
    t0 = time.perf_counter()
    problem = _problem(case)
    out["build_s"] = time.perf_counter() - t0

    def newton(p, theta):
        return lie_opt.solve(p, "newton", init=theta, throw=False, matmul_precision=None)

    theta0 = problem.initial_guess()
    with jax.default_matmul_precision("float32"):
        t0 = time.perf_counter()
        traced = jax.jit(newton).trace(problem, theta0)
        out["trace_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        lowered = traced.lower()
        out["lower_s"] = time.perf_counter() - t0
        out["stablehlo_lines"] = lowered.as_text().count("\n")
        t0 = time.perf_counter()
        compiled = lowered.compile()
        out["compile_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = jax.block_until_ready(compiled(problem, theta0))
    out["first_run_s"] = time.perf_counter() - t0
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(problem, theta0))
        runs.append(time.perf_counter() - t0)
    out["warm_run_s"] = min(runs)
    out.update(iterations=int(r.iterations), status=lie_opt.Status(int(r.status)).name,
               cost=float(r.cost))
    return out


def _run(cmd: list[str], env: dict, cwd: str | None = None) -> tuple[float, str]:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return wall, p.stdout


def measure(case: str, baseline: str | None = None) -> dict:
    row = dict(case=case)
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, LIE_OPT_CACHE_DIR=cache)
        env.pop("LIE_OPT_NO_CACHE", None)
        me = [sys.executable, __file__, "--child", case]
        for label in ("cold", "again"):
            wall, stdout = _run(me, env)
            row[label] = dict(json.loads(stdout.strip().splitlines()[-1]), process_s=wall)
        if case != "panda":
            cli = [sys.executable, "-m", "lie_opt", "run", case, "--method", "newton",
                   "--no-figures", "--out", out]
            with tempfile.TemporaryDirectory() as cli_cache:
                env_cli = dict(env, LIE_OPT_CACHE_DIR=cli_cache)
                row["command_cold_s"] = _run(cli, env_cli, out)[0]
                row["command_again_s"] = _run(cli, env_cli, out)[0]
            if baseline is not None:
                env_base = dict(env, PYTHONPATH=str(Path(baseline).resolve()))
                base_cli = [a for a in cli if a != "--no-cache"]
                row["baseline_command_cold_s"] = _run(base_cli, env_base, out)[0]
                row["baseline_command_again_s"] = _run(base_cli, env_base, out)[0]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--out", default=None, help="JSON file for the results")
    ap.add_argument("--baseline", default=None, help="a checkout of another lie_opt version")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child)))
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    import lie_opt

    rows = []
    for case in args.cases:
        row = measure(case, args.baseline)
        rows.append(row)
        c, a = row["cold"], row["again"]
        print(f"{case:13s} trace {c['trace_s']:5.2f} s  lower {c['lower_s']:5.2f} s  compile "
              f"{c['compile_s']:6.2f} s ({c['stablehlo_lines']} lines)  first {c['first_run_s']:.3f} s  "
              f"warm {c['warm_run_s'] * 1e3:7.1f} ms | again: compile {a['compile_s']:5.2f} s, "
              f"process {c['process_s']:5.1f} -> {a['process_s']:5.1f} s | command "
              f"{row.get('command_cold_s', float('nan')):5.1f} -> {row.get('command_again_s', float('nan')):5.1f} s"
              f" (baseline {row.get('baseline_command_cold_s', float('nan')):5.1f} -> "
              f"{row.get('baseline_command_again_s', float('nan')):5.1f} s)", flush=True)
    record = dict(machine=lie_opt.machine_info(), load=os.getloadavg(), rows=rows,
                  baseline=args.baseline, command=" ".join(sys.argv),
                  time_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
