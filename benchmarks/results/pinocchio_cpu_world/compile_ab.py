"""Compile time and run time of jit(vmap(pass)) over 1024 random states, one tree at a time:
REPO (a checkout) first on sys.path; passes first_order and the contracted Hessian; each with
XLA's default options and with lie_opt's CPU options. Usage:

    for r in OLD NEW OLD NEW; do REPO=$r python compile_ab.py 7 panda 28; done
"""
import os, sys, time
sys.path.insert(0, os.environ["REPO"])
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import lie_opt
from lie_opt.models.generators import random_chain_xml
B = 1024
for name in sys.argv[1:]:
    if name == "panda":
        m = lie_opt.robots.load("panda"); m = m.replace(damping=0*m.damping, armature=0*m.armature, stiffness=0*m.stiffness)
    else:
        m = lie_opt.load_mjcf(random_chain_xml(int(name), seed=0))
    n = m.n
    X = [jnp.asarray(a) for a in np.random.default_rng(0).uniform(-1, 1, (4, B, n))]
    fns = {"first": lambda q, qd, qdd, l: lie_opt.inverse_dynamics_derivatives(m, q, qd, qdd),
           "contracted": lambda q, qd, qdd, l: lie_opt.inverse_dynamics_contracted_hessian(m, q, qd, qdd, l)}
    for k, f in fns.items():
        for opt in ("defaults", "lie_opt"):
            o = None if opt == "defaults" else {"xla_cpu_use_fusion_emitters": False}
            lo = jax.jit(jax.vmap(f), compiler_options=o).lower(*X)
            t0 = time.perf_counter(); c = lo.compile(); ct = time.perf_counter() - t0
            ts = []
            for _ in range(5):
                t = time.perf_counter(); jax.block_until_ready(c(*X)); ts.append(time.perf_counter() - t)
            print(f"{os.environ['REPO'][-5:]} {name:>6} {k:>10} {opt:8} compile {ct:5.2f} s run {1e6*np.median(ts)/B:7.2f} us", flush=True)
