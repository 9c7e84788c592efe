"""Cold start: what a user waits for before the first solve, and on the second run.

For each case (the three case studies and the Franka Panda from example-robot-data), in fresh
processes: the Newton solve program's trace, lower and compile times (with
``lie_opt.compiler_options()``, and with XLA's default options beside them) and its StableHLO
size, the first and a warm solve, once with an empty persistent cache ("cold") and once more
with the cache the first process left ("again"); then the whole command ``lie-opt run CASE
--method newton --no-figures`` (the Panda: ``lie-opt solve panda ...`` with the same problem)
cold and again, whose solve loads the stored program on the second run.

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
    """Stage times of one Newton solve program in this process (the cache is set by the parent)."""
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
    options = getattr(lie_opt, "compiler_options", lambda: None)()
    with jax.default_matmul_precision("float32"):
        t0 = time.perf_counter()
        traced = jax.jit(newton).trace(problem, theta0)
        out["trace_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        lowered = traced.lower()
        out["lower_s"] = time.perf_counter() - t0
        out["stablehlo_lines"] = lowered.as_text().count("\n")
        t0 = time.perf_counter()
        compiled = lowered.compile(options) if options else lowered.compile()
        out["compile_s"] = time.perf_counter() - t0
        if options:  # the same program with XLA's defaults, for comparison
            t0 = time.perf_counter()
            default = lowered.compile()
            out["compile_default_s"] = time.perf_counter() - t0
            out["warm_run_default_s"] = _best(default, problem, theta0)
    t0 = time.perf_counter()
    r = jax.block_until_ready(compiled(problem, theta0))
    out["first_run_s"] = time.perf_counter() - t0
    out["warm_run_s"] = _best(compiled, problem, theta0)
    out.update(iterations=int(r.iterations), status=lie_opt.Status(int(r.status)).name,
               cost=float(r.cost))
    return out


def _best(compiled, *args, repeats: int = 3) -> float:
    import jax

    jax.block_until_ready(compiled(*args))
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        walls.append(time.perf_counter() - t0)
    return min(walls)


def _command(case: str) -> list[str]:
    """The command a user runs for the case (the Panda through ``lie-opt solve``)."""
    if case != "panda":
        return ["run", case]
    import lie_opt

    cs = lie_opt.models.case_study(case)
    numbers = lambda a: " ".join(repr(float(v)) for v in a)
    return ["solve", "panda", "--start", numbers(cs["start"]), "--goal", numbers(cs["goal"]),
            "--duration", str(cs["duration"]), "--control-points", str(cs["num_control_points"])]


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
        cli = [sys.executable, "-m", "lie_opt", *_command(case), "--method", "newton",
               "--no-figures", "--out", out]
        versions = [("command", env)]
        if baseline is not None:
            versions.append(("baseline_command", dict(env, PYTHONPATH=str(Path(baseline).resolve()))))
        for name, env_v in versions:
            with tempfile.TemporaryDirectory() as cli_cache:
                env_cli = dict(env_v, LIE_OPT_CACHE_DIR=cli_cache)
                row[f"{name}_cold_s"] = _run(cli, env_cli, out)[0]
                row[f"{name}_again_s"] = _run(cli, env_cli, out)[0]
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
              f"{c['compile_s']:6.2f} s (XLA defaults {c.get('compile_default_s', float('nan')):6.2f} s; "
              f"{c['stablehlo_lines']} lines)  first {c['first_run_s']:.3f} s  warm "
              f"{c['warm_run_s'] * 1e3:7.1f} ms (defaults {c.get('warm_run_default_s', float('nan')) * 1e3:7.1f} ms)"
              f" | again: compile {a['compile_s']:5.2f} s | command "
              f"{row['command_cold_s']:5.1f} -> {row['command_again_s']:5.1f} s (baseline "
              f"{row.get('baseline_command_cold_s', float('nan')):5.1f} -> "
              f"{row.get('baseline_command_again_s', float('nan')):5.1f} s)", flush=True)
    record = dict(machine=lie_opt.machine_info(), load=os.getloadavg(), rows=rows,
                  baseline=args.baseline, command=" ".join(sys.argv),
                  time_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
