"""The products X_j . Y_c of the derivative passes as broadcast products (elementwise) against
dots, side by side in one process (derivatives.DENSE_PRODUCTS_MIN_LINKS set before each trace):

    python benchmarks/results/hessian_blocks_cpu/products_ab.py MODEL BATCH ROUNDS

MODEL: a name of the benchmarks' model store (see ab.py; LIE_OPT_MODEL_STORE as there).
"""
import os, sys, time, jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import lie_opt
from lie_opt._src import derivatives as D
from benchmarks.common import ModelStore
opts = lie_opt.compiler_options()
name, B, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
m = ModelStore(os.environ.get("LIE_OPT_MODEL_STORE")).get(name)
n = m.n
rng = np.random.default_rng(0)
args = tuple(jnp.asarray(rng.uniform(-1, 1, (B, n))) for _ in range(4))
fns = {}
for thr, tag in [(100, "elem"), (0, "dense")]:
    D.DENSE_PRODUCTS_MIN_LINKS = thr
    for p, f in [("first", lambda q, qd, qdd, lam: D._first_order(m, q, qd, qdd, None)),
                 ("contracted", lambda q, qd, qdd, lam: D._contracted(m, q, qd, qdd, lam, None)),
                 ("full", lambda q, qd, qdd, lam: D._second_order(m, q, qd, qdd, None))]:
        fns[(p, tag)] = jax.jit(jax.vmap(f), compiler_options=opts).lower(*args).compile()
ts = {k: [] for k in fns}
for _ in range(rounds):
    for k, f in fns.items():
        t0 = time.perf_counter(); jax.block_until_ready(f(*args)); ts[k].append(time.perf_counter() - t0)
for p in ("first", "contracted", "full"):
    e, d = (1e6 * np.median(ts[(p, t)]) / B for t in ("elem", "dense"))
    print(f"{name} {p:10s} elementwise {e:8.4g} us  dense {d:8.4g} us  elem/dense {e/d:.2f}x", flush=True)
