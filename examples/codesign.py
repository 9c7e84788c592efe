"""Gradients through the solve: the optimal effort's sensitivity to a payload and to a link
length, and a small co-design loop that tunes a shoulder spring (stiffness and rest angle) to
minimize the optimal effort (optax, gradients by implicit differentiation at each optimum).
Run: python examples/codesign.py
"""

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import optax

import lie_opt

model = lie_opt.models.two_link()  # two 1 m, 1 kg rods; link 2's inertia is inertias[1]
problem = lie_opt.MinEffortProblem(model, [-np.pi / 2, 0.0], [np.pi / 2, 0.0], 1.0, 9)
G2 = np.asarray(model.inertias[1])
# A point payload of mass mp at link 2's far end (x = 1 m in its frame), as a spatial inertia.
TIP = lie_opt.lie.spatial_inertia(1.0, np.array([1.0, 0.0, 0.0]), np.zeros((3, 3)))


def with_payload(mp, length=None):
    m = model.replace(inertias=model.inertias.at[1].set(G2 + mp * TIP))
    if length is not None:  # link 1's length: joint 2 sits at x = length on link 1
        m = m.replace(home=m.home.at[1, 0, 3].set(length))
    return problem.with_model(m)


@jax.jit
def optimal_effort(mp, length):
    return lie_opt.solve(with_payload(mp, length), throw=False, matmul_precision=None).cost


d_effort = jax.jit(jax.grad(optimal_effort, argnums=(0, 1)))

# 1. Sensitivity to the payload, against a central difference of two re-solves.
t0 = time.perf_counter()
J0 = float(optimal_effort(0.0, 1.0))
dJ_dmp, dJ_dL = (float(g) for g in d_effort(0.0, 1.0))
h = 1e-4
fd = float((optimal_effort(h, 1.0) - optimal_effort(-h, 1.0)) / (2 * h))
print(f"optimal effort {J0:.6f}; dJ*/d payload = {dJ_dmp:.6f} per kg "
      f"(central difference of re-solves {fd:.6f}; relative gap {abs(dJ_dmp - fd) / abs(fd):.1e}); "
      f"dJ*/d length = {dJ_dL:.4f} per m ({time.perf_counter() - t0:.1f} s, compilation included)")

# 2. Co-design: a torsion spring at the shoulder, tau_1 += k (q_1 - q_rest); choose (k, q_rest)
#    to minimize the optimal effort of the lift.
@jax.jit
def spring_effort(p):
    m = model.replace(stiffness=model.stiffness.at[0].set(p[0]),
                      springref=model.springref.at[0].set(p[1]))
    return lie_opt.solve(problem.with_model(m), throw=False, matmul_precision=None).cost


value_and_grad = jax.jit(jax.value_and_grad(spring_effort))
opt = optax.adam(0.5)
p = jnp.array([1.0, 0.0])
state = opt.init(p)
t0 = time.perf_counter()
for k in range(60):
    J, g = value_and_grad(p)
    if k % 15 == 0:
        print(f"  step {k:2d}: stiffness {float(p[0]):7.3f} N m/rad, rest angle {float(p[1]):+.4f} rad, "
              f"optimal effort {float(J):.4f}")
    updates, state = opt.update(g, state)
    p = optax.apply_updates(p, updates)
J = float(spring_effort(p))
print(f"co-design: stiffness {float(p[0]):.3f} N m/rad, rest angle {float(p[1]):+.4f} rad, optimal "
      f"effort {J:.4f} (no spring: {J0:.4f}); {time.perf_counter() - t0:.1f} s for 60 steps")
