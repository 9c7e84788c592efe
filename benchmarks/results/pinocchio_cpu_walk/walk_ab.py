"""Inverse dynamics jit(vmap) with the tree walk as lax.scan and unrolled, side by side in one
process (calls alternating, 9 rounds), at n = 28 and 64 over 64 and 1024 states, compiled with
lie_opt.compiler_options(): python benchmarks/results/pinocchio_cpu_walk/walk_ab.py"""
import sys, time
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import lie_opt
from lie_opt.models.generators import random_chain_xml
opts = lie_opt.compiler_options()
for n in (28, 64):
    m = lie_opt.load_mjcf(random_chain_xml(n, seed=0))
    for B in (64, 1024):
        X = [jnp.asarray(a) for a in np.random.default_rng(0).uniform(-1, 1, (3, B, n))]
        fs, cs = {}, {}
        for w in ("scan", "loop"):
            mw = m.replace(tree_walk=w)
            lo = jax.jit(jax.vmap(lambda q, qd, qdd: lie_opt.inverse_dynamics(mw, q, qd, qdd)), compiler_options=opts).lower(*X)
            t0 = time.perf_counter(); fs[w] = lo.compile(); cs[w] = time.perf_counter() - t0
        assert np.allclose(fs["scan"](*X), fs["loop"](*X), rtol=1e-12, atol=1e-9)
        ts = {w: [] for w in fs}
        for _ in range(9):
            for w, f in fs.items():
                t0 = time.perf_counter(); jax.block_until_ready(f(*X)); ts[w].append(time.perf_counter() - t0)
        print(f"n={n} B={B}: " + "  ".join(f"{w} {1e6*np.median(t)/B:6.2f} us (min {1e6*min(t)/B:6.2f}), compile {cs[w]:.1f} s" for w, t in ts.items()), flush=True)
