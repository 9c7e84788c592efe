"""Cold start: what a user waits for before the first solve, and on the second run.

For each case (the three case studies and the Franka Panda from example-robot-data), in fresh
processes: the Newton solve program's trace, lower and compile times (with
``lie_opt.compiler_options()``, and with XLA's default options beside them) and its StableHLO
size, the first and a warm solve, once with an empty persistent cache ("cold") and once more
with the cache the first process left ("again"); then the whole command ``lie-opt run CASE
--method newton --no-figures`` (the Panda: ``lie-opt solve panda ...`` with the same problem)
cold and again, whose solve loads the stored program on the second run; the command compiles
with its default (fast-compile) options, so a ``--baseline`` before that default compares two
settings as well as two versions.

    python benchmarks/bench_cold_start.py [--cases two_link closed_chain rower panda]
                                          [--baseline DIR] [--rounds R] [--out FILE.json]

``--baseline DIR``: a checkout of another version of lie_opt (e.g. ``git worktree add DIR REV``)
measured the same way in the same run, side by side (stages and command); ``--rounds R`` repeats
every measurement R times with the versions alternating, and the summary gives the spread.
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


def measure(case: str, baseline: str | None = None, rounds: int = 1) -> dict:
    """One case: per version (this checkout, then ``baseline``) and round, the stage times of a
    cold and an again process and the whole command cold and again; the versions alternate
    within each round, so a drift of the machine's speed falls on both alike. Every entry is a
    list over the rounds."""
    row = dict(case=case)
    here = str(Path(__file__).resolve().parent.parent)  # this checkout, wherever lie_opt is installed
    versions = [("", here)] + ([("baseline_", str(Path(baseline).resolve()))] if baseline else [])
    me = [sys.executable, __file__, "--child", case]
    for _ in range(rounds):
        for prefix, path in versions:
            env = dict(os.environ)
            env.pop("LIE_OPT_NO_CACHE", None)
            env["PYTHONPATH"] = path
            with tempfile.TemporaryDirectory() as cache:
                env["LIE_OPT_CACHE_DIR"] = cache
                for label in ("cold", "again"):
                    wall, stdout = _run(me, env)
                    row.setdefault(prefix + label, []).append(
                        dict(json.loads(stdout.strip().splitlines()[-1]), process_s=wall))
            cli = [sys.executable, "-m", "lie_opt", *_command(case), "--method", "newton",
                   "--no-figures"]
            with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
                env["LIE_OPT_CACHE_DIR"] = cache
                for label in ("cold", "again"):
                    row.setdefault(f"{prefix}command_{label}_s", []).append(
                        _run([*cli, "--out", out], env, out)[0])
    return row


def _summary(row: dict, prefix: str = "") -> str:
    """One version's line: each figure as min-max over the rounds."""
    span = lambda v: f"{min(v):5.2f}" if len(v) == 1 else f"{min(v):5.2f}-{max(v):5.2f}"
    cold, again = row[prefix + "cold"], row[prefix + "again"]
    get = lambda runs, key: [r.get(key, float("nan")) for r in runs]
    return (f"trace {span(get(cold, 'trace_s'))} s  lower {span(get(cold, 'lower_s'))} s  compile "
            f"{span(get(cold, 'compile_s'))} s (XLA defaults {span(get(cold, 'compile_default_s'))} s; "
            f"{cold[0]['stablehlo_lines']} lines)  warm run {span([1e3 * v for v in get(cold, 'warm_run_s')])} ms"
            f" | again: compile {span(get(again, 'compile_s'))} s | command "
            f"{span(row[prefix + 'command_cold_s'])} -> {span(row[prefix + 'command_again_s'])} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--out", default=None, help="JSON file for the results")
    ap.add_argument("--baseline", default=None, help="a checkout of another lie_opt version")
    ap.add_argument("--rounds", type=int, default=1,
                    help="measure each version this many times, the versions alternating")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child)))
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    import lie_opt

    rows = []
    for case in args.cases:
        row = measure(case, args.baseline, args.rounds)
        rows.append(row)
        print(f"{case:13s} {_summary(row)}", flush=True)
        if args.baseline:
            print(f"{'  baseline':13s} {_summary(row, 'baseline_')}", flush=True)
    record = dict(machine=lie_opt.machine_info(), load=os.getloadavg(), rows=rows,
                  baseline=args.baseline, command=" ".join(sys.argv),
                  time_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    if args.out:
        Path(args.out).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
