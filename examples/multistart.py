"""Global search by many seeds: solve_multistart against a single solve from the straight-line
guess, on the two-link lift, the Franka Panda (example-robot-data) and the rower.
Run: python examples/multistart.py [--seeds 16] [--cases lift panda rower]
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np

import lie_opt


def case_problem(name):
    cs = lie_opt.models.case_study(name)
    return lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                    cs["num_control_points"], **cs["closed_kwargs"])


CASES = {"lift": lambda: case_problem("two_link"), "panda": lambda: case_problem("panda"),
         "rower": lambda: case_problem("rower")}

ap = argparse.ArgumentParser()
ap.add_argument("--seeds", type=int, default=16)
ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
args = ap.parse_args()
lie_opt.enable_compilation_cache()
for name in args.cases:
    problem = CASES[name]()
    t0 = time.perf_counter()
    single = lie_opt.solve(problem, throw=False)
    t_single = time.perf_counter() - t0
    t0 = time.perf_counter()
    best, members = lie_opt.solve_multistart(problem, num_starts=args.seeds, seed=0)
    t_multi = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(lie_opt.solve_multistart(problem, num_starts=args.seeds, seed=0))
    t_warm = time.perf_counter() - t0
    ok = np.asarray(members.converged)
    distinct = np.unique(np.round(np.asarray(members.cost)[ok], 4))
    print(f"{name:6s} single solve: cost {float(single.cost):.6f} "
          f"({lie_opt.Status(int(single.status)).name}, {t_single:.1f} s with compilation) | "
          f"{args.seeds} seeds: best {float(best.cost):.6f}, {ok.sum()} converged, "
          f"{len(distinct)} distinct optima {distinct[:6].tolist()}, "
          f"{t_multi:.1f} s with compilation, {t_warm:.2f} s warm", flush=True)
