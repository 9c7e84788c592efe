"""The cost Hessian's per-sample passes: program size, compile time and run time, for A/B runs of
two versions side by side (run it once per version, alternating, with PYTHONPATH set to each).

For the two-link arm and random 7- and 28-joint chains (9 control points, random boundary
values): jit(vmap(problem.cost_grad_hessian)) over 64 parameter vectors (StableHLO lines,
lower + compile seconds with lie_opt's compiler options, median run of 7), and for the two-link
arm the whole Newton solve program (lines, lower + compile). One JSON line per model.

    for v in A B A B; do PYTHONPATH=<tree of v> python benchmarks/bench_shared_pass.py; done
"""

import json
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import lie_opt  # noqa: E402
import lie_opt.models  # noqa: E402
from lie_opt.models.generators import random_chain_xml  # noqa: E402


def main() -> None:
    opts = lie_opt.compiler_options()
    cases = {"two_link": lie_opt.models.two_link(),
             "chain_7": lie_opt.load_mjcf(random_chain_xml(7, seed=5, prismatic_fraction=0.0)),
             "chain_28": lie_opt.load_mjcf(random_chain_xml(28, seed=5, prismatic_fraction=0.0))}
    for name, m in cases.items():
        n = m.n
        rng = np.random.default_rng(1)
        p = lie_opt.MinEffortProblem(m, rng.uniform(-.5, .5, n), rng.uniform(-.5, .5, n), 1.0,
                                     num_control_points=9)
        th = p.initial_guess()
        ths = th + 0.05 * jnp.asarray(rng.normal(size=(64,) + th.shape))
        t0 = time.perf_counter()
        lowered = jax.jit(jax.vmap(lambda t: p.cost_grad_hessian(t))).lower(ths)
        row = dict(lines=lowered.as_text().count("\n"))
        compiled = lowered.compile(opts)
        row["compile_s"] = time.perf_counter() - t0
        jax.block_until_ready(compiled(ths))
        ts = []
        for _ in range(7):
            t1 = time.perf_counter()
            jax.block_until_ready(compiled(ths))
            ts.append(time.perf_counter() - t1)
        row["run_ms"] = 1e3 * float(np.median(ts))
        out = compiled(ths)
        row.update(J=float(out[0][0]), H00=float(out[2][0, 0, 0]))
        if name == "two_link":
            t0 = time.perf_counter()
            lowered = jax.jit(lambda pr, th: lie_opt.solve(pr, init=th, throw=False).cost).lower(p, th)
            row["solve_lines"] = lowered.as_text().count("\n")
            lowered.compile(opts)
            row["solve_compile_s"] = time.perf_counter() - t0
        print(json.dumps({name: row, "lie_opt": lie_opt.__file__}), flush=True)


if __name__ == "__main__":
    main()
