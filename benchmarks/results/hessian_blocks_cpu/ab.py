"""Side by side in one process: lie_opt's derivative passes against those of another copy of
lie_opt/_src/derivatives.py (an older commit's), jit(vmap) over a batch, alternating calls.

    git show <commit>:lie_opt/_src/derivatives.py > /tmp/derivatives_old.py
    python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_old.py MODEL BATCH ROUNDS PASS...

MODEL: a name of the benchmarks' model store (random_chain_N, robot_panda, ...), built from MJCF,
or read from the folder LIE_OPT_MODEL_STORE names (exported models: no mujoco needed); PASS:
first, contracted, full. Prints per-state medians, old / new and the largest relative
difference of the outputs. On a GPU add BATCH and ROUNDS as usual; the default backend is used.
"""

import importlib.util
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import lie_opt  # noqa: E402
from benchmarks.common import ModelStore, time_alternating  # noqa: E402
from lie_opt._src import derivatives as new  # noqa: E402

path, name, B, rounds, passes = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5:]
spec = importlib.util.spec_from_file_location("lie_opt._src.derivatives_old", path)
old = importlib.util.module_from_spec(spec)
spec.loader.exec_module(old)
model = ModelStore(os.environ.get("LIE_OPT_MODEL_STORE")).get(name)
rng = np.random.default_rng(0)
args = tuple(jnp.asarray(rng.uniform(-1, 1, (B, model.n))) for _ in range(4))
calls = {
    "first": lambda mod: lambda q, qd, qdd, lam: mod._first_order(model, q, qd, qdd, None),
    "contracted": lambda mod: lambda q, qd, qdd, lam: mod._contracted(model, q, qd, qdd, lam, None),
    "full": lambda mod: lambda q, qd, qdd, lam: mod._second_order(model, q, qd, qdd, None),
}
opts = lie_opt.compiler_options()
fns = {(p, tag): jax.jit(jax.vmap(calls[p](mod)), compiler_options=opts)
       for p in passes for tag, mod in (("old", old), ("new", new))}
compile_s, outs = {}, {}
for k, f in fns.items():
    t0 = time.perf_counter()
    outs[k] = jax.block_until_ready(f(*args))
    compile_s[k] = time.perf_counter() - t0
times = time_alternating(fns, args, rounds)
print(f"{name} (n = {model.n}), batch {B}, {rounds} rounds, {jax.devices()[0].device_kind}")
for p in passes:
    err = max(float(jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(a)))
              for a, b in zip(jax.tree.leaves(outs[(p, "old")]), jax.tree.leaves(outs[(p, "new")])))
    t_old, t_new = (1e6 * np.median(times[(p, t)]) / B for t in ("old", "new"))
    print(f"  {p:10s} old {t_old:9.4g} us (compile {compile_s[(p, 'old')]:.1f} s)   new {t_new:9.4g} us "
          f"(compile {compile_s[(p, 'new')]:.1f} s)   old/new {t_old / t_new:.2f}x   max rel diff {err:.1e}",
          flush=True)
