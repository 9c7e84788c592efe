"""Side by side in one process: lie_opt's passes against those of another copy of their module
(an older commit's, or a variant), jit(vmap) over a batch, alternating calls.

    git show <commit>:lie_opt/_src/derivatives.py > /tmp/derivatives_old.py
    python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/derivatives_old.py MODEL BATCH ROUNDS PASS...
    git show <commit>:lie_opt/_src/dynamics.py > /tmp/dynamics_old.py
    python benchmarks/results/hessian_blocks_cpu/ab.py /tmp/dynamics_old.py MODEL BATCH ROUNDS id

MODEL: a name of the benchmarks' model store (random_chain_N, robot_panda, ...), built from MJCF,
or read from the folder LIE_OPT_MODEL_STORE names (exported models: no mujoco needed); PASS:
first, contracted, full (derivatives.py), or id (inverse dynamics, dynamics.py); one module's
passes per run. ``--reuse-host-memory`` first applies ``lie_opt.reuse_host_memory()``. Prints
per-state medians, old / new (of the medians, and of the fastest calls) and the largest relative
difference of the outputs. On a GPU add
BATCH and ROUNDS as usual; the default backend is used.
"""

import importlib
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

argv = [a for a in sys.argv[1:] if a != "--reuse-host-memory"]
if len(argv) < len(sys.argv) - 1:
    lie_opt.reuse_host_memory()
path, name, B, rounds, passes = argv[0], argv[1], int(argv[2]), int(argv[3]), argv[4:]
module = "dynamics" if passes == ["id"] else "derivatives"
if module == "derivatives" and "id" in passes:
    sys.exit("ab.py: id compares dynamics.py, the other passes derivatives.py; run them apart")
new = importlib.import_module(f"lie_opt._src.{module}")
spec = importlib.util.spec_from_file_location(f"lie_opt._src.{module}_old", path)
old = importlib.util.module_from_spec(spec)
spec.loader.exec_module(old)
model = ModelStore(os.environ.get("LIE_OPT_MODEL_STORE")).get(name)
rng = np.random.default_rng(0)
args = tuple(jnp.asarray(rng.uniform(-1, 1, (B, model.n))) for _ in range(4))
calls = {
    "id": lambda mod: lambda q, qd, qdd, lam: mod.inverse_dynamics(model, q, qd, qdd),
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
          f"(compile {compile_s[(p, 'new')]:.1f} s)   old/new {t_old / t_new:.2f}x (fastest calls "
          f"{min(times[(p, 'old')]) / min(times[(p, 'new')]):.2f}x)   max rel diff {err:.1e}",
          flush=True)
