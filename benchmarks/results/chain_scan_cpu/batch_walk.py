"""solve_batch over 256 random pairs (max_iter 30) and one solve, with the walk unrolled and
scanned, alternating twice in one process: python benchmarks/results/chain_scan_cpu/batch_walk.py
random_chain_7 robot_panda (from the repository root). "first" includes the compile."""
import sys, time, jax, numpy as np
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, ".")
from benchmarks import common
import lie_opt
store = common.ModelStore("benchmarks/results/models")
for name in sys.argv[1:]:
    base = common.problem(store, name, 9)
    n = base.num_coordinates
    starts, goals = np.random.default_rng(1256).uniform(-0.5, 0.5, (2, 256, n))
    res = {}
    for walk in ("loop", "scan", "loop", "scan"):
        prob = lie_opt.MinEffortProblem(base.dynamics.model.replace(tree_walk=walk), base.start, base.goal, base.duration, 9)
        t0 = time.perf_counter(); r = lie_opt.solve_batch(prob, starts, goals, max_iter=30, gtol=1e-8, slots=None); jax.block_until_ready(r.params); first = time.perf_counter() - t0
        ts = []
        for _ in range(2):
            t0 = time.perf_counter(); r = lie_opt.solve_batch(prob, starts, goals, max_iter=30, gtol=1e-8, slots=None); jax.block_until_ready(r.params); ts.append(time.perf_counter() - t0)
        t0 = time.perf_counter(); s1 = lie_opt.solve(prob); jax.block_until_ready(s1.params); one_first = time.perf_counter() - t0
        t0 = time.perf_counter(); s1 = lie_opt.solve(prob); jax.block_until_ready(s1.params); one = time.perf_counter() - t0
        print(f"{name} {walk}: batch256 first {first:.1f} s, warm {min(ts):.2f} s, iters {int(np.max(r.iterations))}, cost med {np.median(np.asarray(r.cost)):.6g} | solve first {one_first:.2f} s warm {one*1e3:.1f} ms", flush=True)
