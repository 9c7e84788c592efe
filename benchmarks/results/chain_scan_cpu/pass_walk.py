"""The bare passes jit(vmap) over 1024 states with the walk unrolled and scanned, compiled in one
process and called alternately (9 rounds, medians): python benchmarks/results/chain_scan_cpu/pass_walk.py
random_chain_7 robot_panda random_chain_14 (from the repository root)."""
import sys, time, jax, numpy as np, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, ".")
from benchmarks import common, bench_passes
import lie_opt
store = common.ModelStore("benchmarks/results/models")
B = 1024
for name in sys.argv[1:]:
    m = store.get(name); n = m.n
    X = [jnp.asarray(a) for a in np.random.default_rng(0).uniform(-1, 1, (4, B, n))]
    for q in ("id", "first", "contracted"):
        fs = {}
        for w in ("loop", "scan"):
            mw = m.replace(tree_walk=w)
            f = jax.jit(jax.vmap(lambda *s, mw=mw: bench_passes.pass_fn(q)(mw, *s)), compiler_options=lie_opt.compiler_options())
            t0 = time.perf_counter(); c = f.lower(*X).compile(); fs[w] = (c, time.perf_counter() - t0)
        ts = {w: [] for w in fs}
        for _ in range(9):
            for w, (c, _) in fs.items():
                t0 = time.perf_counter(); jax.block_until_ready(c(*X)); ts[w].append(time.perf_counter() - t0)
        r = {w: 1e6 * np.median(t) / B for w, t in ts.items()}
        print(f"{name} {q}: loop {r['loop']:.2f} us ({fs['loop'][1]:.1f} s) scan {r['scan']:.2f} us ({fs['scan'][1]:.1f} s) scan/loop {r['scan']/r['loop']:.2f}", flush=True)
