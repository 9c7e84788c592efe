"""One jitted Newton solve of the two-link lift (the paper's first case study).

`lie_opt.solve` is jittable end to end (a `lax.while_loop`), so the whole optimization compiles
into one XLA program; here it is jitted as a function of the goal, so that a second goal reuses
the compiled program. Run: python examples/jit_solve.py
"""

import functools
import time

import jax

jax.config.update("jax_enable_x64", True)  # float64, as everywhere in lie_opt

import numpy as np

import lie_opt
import lie_opt.models

model = lie_opt.models.two_link()  # two 1 m, 1 kg rods in the vertical x-z plane
problem = lie_opt.MinEffortProblem(
    model, start=[-np.pi / 2, 0.0], goal=[np.pi / 2, 0.0], duration=1.0, num_control_points=9
)


# lie_opt.compiler_options(): the XLA options lie_opt's own programs compile with (on a CPU
# about half the compile time of XLA's defaults, at the same speed).
@functools.partial(jax.jit, compiler_options=lie_opt.compiler_options())
def lift(goal):
    # Inside jit a solve never raises: failures are in result.status.
    return lie_opt.solve(problem.with_boundary(goal=goal), method="newton")


for goal, label in [([np.pi / 2, 0.0], "straight up"), ([np.pi / 4, np.pi / 2], "elbow bent")]:
    t0 = time.perf_counter()
    result = jax.block_until_ready(lift(np.asarray(goal)))
    dt = time.perf_counter() - t0
    print(
        f"goal {label:12s}: cost {float(result.cost):.10g}, {int(result.iterations)} iterations, "
        f"status {lie_opt.Status(int(result.status)).name}, |grad| {float(result.grad_norm):.2e} "
        f"({dt:.3f} s{', compilation included' if label == 'straight up' else ''})"
    )

tau = result.torques(num=5)  # actuator torques on 5 times over [0, T]
print("torques of the last solve at t = 0, T/4, ..., T:\n", np.round(np.asarray(tau), 3))
