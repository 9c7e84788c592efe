"""Where the full tensor's block assembly spends its time: the masked products over pairs of
joints, the masks and concatenation, and H = M + M^T, timed apart on random inputs of a chain's
shapes (jit(vmap) over a batch, lie_opt's compiler options, alternating calls).

    PYTHONPATH=. python benchmarks/results/unit_jets_cpu/assembly.py N BATCH ROUNDS

Variants, each for every unit weight vector i (leading axis n): "assembly" is the code's form
(the derivatives module's Hessian blocks after the jets: products over all 3n columns, masked,
concatenated, plus the transpose); "no transpose" stops at M; "products" returns the four
products only; "dense" are the same three with the products as dots (einsum); "where" selects
the up / down products with jnp.where instead of multiplying by the masks; "blocks" forms the
(q, qd) x (q, qd) blocks of M + M^T one by one instead of transposing the whole (3n, 3n) M.
"""

import sys

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

import lie_opt  # noqa: E402
from benchmarks.common import time_alternating  # noqa: E402
from lie_opt import lie  # noqa: E402

n, B, rounds = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
anc = np.tril(np.ones((n, n)))  # a chain: joint k is up the tree from j iff k <= j
eye, down = np.eye(n), np.triu(np.ones((n, n)), 1)
rng = np.random.default_rng(0)
shapes = dict(X=(n, n, 12), U=(3 * n, 12), L=(n, n, 6), D=(3 * n, 6), ug=(n, 6), Aqd=(n, n, 6),
              SdS=(2 * n, 6), dq=(n, 3 * n), dqd=(n, 2 * n))
args = [jnp.asarray(rng.standard_normal((B,) + s)) for s in shapes.values()]


def T(x):
    return jnp.swapaxes(x, -1, -2)


def variant(dense=False, upto="H", select=False, blocks=False):
    def pairs(X, Y):
        return jnp.einsum("...jk,...ck->...jc", X, Y) if dense else lie.small_matmul(X, T(Y))

    def f(X, U, L, D, ug, Aqd, SdS, dq, dqd):
        P1, P2, ugL, P3 = pairs(X, U), pairs(L, D), pairs(ug, L), pairs(Aqd, SdS)
        if upto == "products":
            return P1, P2, ugL, P3
        zero = jnp.zeros_like(ugL)
        if select:
            M_q = jnp.where(np.tile(anc, 3) > 0, P1 - jnp.concatenate([ugL, zero, zero], -1),
                            jnp.where(np.tile(down, 3) > 0, P2, 0.0))
        else:
            M_q = (np.tile(anc, 3) * P1 + np.tile(down, 3) * P2
                   - jnp.concatenate([anc * ugL, zero, zero], -1))
        M_q = M_q + np.tile(eye, 3) * dq[..., None, :]
        M_qd = np.tile(anc, 2) * P3 - 0.5 * np.tile(eye, 2) * dqd[..., None, :]
        if blocks:
            qq, qqd, qqdd = M_q[..., :n], M_q[..., n:2 * n], M_q[..., 2 * n:]
            qdq, qdqd = M_qd[..., :n], M_qd[..., n:]
            H_qqd = qqd + T(qdq)
            return jnp.concatenate([jnp.concatenate([qq + T(qq), H_qqd, qqdd], -1),
                                    jnp.concatenate([T(H_qqd), qdqd + T(qdqd), zero], -1),
                                    jnp.concatenate([T(qqdd), zero, zero], -1)], -2)
        M = jnp.concatenate([M_q, jnp.concatenate([M_qd, zero], -1),
                             jnp.concatenate([zero] * 3, -1)], -2)
        return M if upto == "M" else M + T(M)
    return f


variants = {"assembly": variant(), "no transpose": variant(upto="M"), "products": variant(upto="products"),
            "dense": variant(dense=True), "dense, no transpose": variant(dense=True, upto="M"),
            "dense products": variant(dense=True, upto="products"), "where": variant(select=True),
            "blocks": variant(blocks=True)}
opts = lie_opt.compiler_options()
fns = {k: jax.jit(jax.vmap(f), compiler_options=opts) for k, f in variants.items()}
outs = {k: jax.block_until_ready(f(*args)) for k, f in fns.items()}
for k in ("dense", "where", "blocks"):
    assert float(jnp.max(jnp.abs(outs[k] - outs["assembly"]))) < 1e-10, k
times = time_alternating(fns, args, rounds)
print(f"n = {n}, batch {B}, {rounds} rounds, per state (median):")
for k, v in times.items():
    print(f"  {k:20s} {1e6 * np.median(v) / B:9.4g} us")
