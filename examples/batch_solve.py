"""solve_batch: 256 random start/goal pairs of the two-link arm in one vmapped Newton solve
(``slots=None``), then the same pairs in a pool of 16 solver slots (``slots=16``, what the
default ``slots="auto"`` runs on a CPU).

Each member has its own status and iteration count; one failing member never spoils the batch.
Run: python examples/batch_solve.py
"""

import collections
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np

import lie_opt
import lie_opt.models

B = 256
MAX_ITER = 30  # the median member needs 8 Newton steps; a vmapped loop runs as long as its slowest
problem = lie_opt.MinEffortProblem(
    lie_opt.models.two_link(), start=[-np.pi / 2, 0.0], goal=[np.pi / 2, 0.0], duration=1.0
)
rng = np.random.default_rng(0)
starts = rng.uniform(-np.pi, np.pi, (B, 2))  # joint angles at rest, t = 0
goals = rng.uniform(-np.pi, np.pi, (B, 2))  # at rest, t = 1 s

t0 = time.perf_counter()
batch = jax.block_until_ready(
    lie_opt.solve_batch(problem, starts, goals, method="newton", max_iter=MAX_ITER, slots=None)
)
first_s = time.perf_counter() - t0
t0 = time.perf_counter()
batch = jax.block_until_ready(
    lie_opt.solve_batch(problem, starts, goals, method="newton", max_iter=MAX_ITER, slots=None)
)
run_s = time.perf_counter() - t0

statuses = collections.Counter(lie_opt.Status(int(s)).name for s in np.asarray(batch.status))
iters = np.asarray(batch.iterations)
print(f"{B} problems: statuses {dict(statuses)}")
print(f"iterations: median {np.median(iters):.0f}, max {iters.max()} of max_iter {MAX_ITER} "
      "(the vmapped loop runs until every member stops)")
print(f"first call {first_s:.1f} s (compilation included); second call {run_s:.3f} s = "
      f"{B / run_s:.0f} problems/s on {jax.devices()[0].platform}")
i = int(np.argmin(np.asarray(batch.cost)))
print(f"cheapest member {i}: cost {float(batch.cost[i]):.6g}, start {np.round(starts[i], 3)}, "
      f"goal {np.round(goals[i], 3)}; its torques at t = 0, T/2, T:",
      np.round(np.asarray(batch.torques(num=3, i=i)), 3).tolist())

# The same pairs in a pool of 16 slots: a slot takes the next pair as soon as its own stops, so
# the work is the members' iterations summed, not B times the slowest member's.
pooled = lambda: jax.block_until_ready(
    lie_opt.solve_batch(problem, starts, goals, method="newton", max_iter=MAX_ITER, slots=16)
)
pooled()
t0 = time.perf_counter()
pool = pooled()
pool_s = time.perf_counter() - t0
same = np.array_equal(np.asarray(pool.status), np.asarray(batch.status))
print(f"pool of 16 slots: {pool_s:.3f} s = {B / pool_s:.0f} problems/s ({run_s / pool_s:.1f}x); "
      f"same statuses {same}, largest cost difference "
      f"{np.nanmax(np.abs(np.asarray(pool.cost) - np.asarray(batch.cost))):.1e}")
