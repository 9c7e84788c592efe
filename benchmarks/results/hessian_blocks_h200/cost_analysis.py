"""XLA's cost analysis of the full tensor's program (jit(vmap) over 64 states, compiled for this
machine's backend), per state: flops, bytes accessed, and the output's own bytes.

    PYTHONPATH=. python benchmarks/results/hessian_blocks_h200/cost_analysis.py
"""
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
import lie_opt
from lie_opt._src import derivatives as D
from benchmarks.common import ModelStore
st = ModelStore("benchmarks/results/models")
B = 64
for name in ["random_chain_7", "robot_panda", "random_chain_14", "random_chain_28"]:
    m = st.get(name); n = m.n
    x = jnp.zeros((B, n))
    f = jax.jit(jax.vmap(lambda q, qd, qdd: D._second_order(m, q, qd, qdd, None)))
    ca = f.lower(x, x, x).compile().cost_analysis()
    ca = ca[0] if isinstance(ca, list) else ca
    print(name, "flops/state", round(ca.get("flops", float("nan")) / B), "bytes accessed/state", round(ca.get("bytes accessed", float("nan")) / B), "output bytes", n * 9 * n * n * 8)
