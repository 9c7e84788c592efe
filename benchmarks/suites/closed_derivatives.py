"""Time per state of the closed-chain torques' first derivatives (m x 3na) and contracted Hessian
lam . d2tau_A/dx_a2 (3na x 3na) of the case studies' ClosedChainDynamics: analytic against
autodiff (through the implicit-function custom_jvp of the dependent-joint solve), jit(vmap) over
``batch`` random states near the reference configuration; per state = call / batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..common import case_problem, fmt_s, rel_err, time_fn


def run(cfg: dict, ctx) -> dict:
    B = cfg["batch"]
    for case in cfg["cases"]:
        dyn = case_problem(ctx.store, case).dynamics
        na, rng = dyn.num_coordinates, np.random.default_rng(7)
        ref = np.asarray(dyn.reference)[dyn.idx_independent]
        X = jnp.asarray(np.concatenate([ref + 0.3 * rng.uniform(-1, 1, (B, na)), rng.normal(size=(B, 2 * na))], 1))
        lam = jnp.asarray(rng.normal(size=(B, dyn.num_torques)))
        split = lambda x: (x[:na], x[na : 2 * na], x[2 * na :])
        passes = dict(first=lambda x, l, m: dyn.torques_and_jacobian(*split(x), m)[1],
                      contracted=lambda x, l, m: dyn.contracted_hessian(*split(x), l, m))
        for quantity, g in passes.items():
            out, recs = {}, {}
            for method in ("analytic", "autodiff"):
                f = jax.jit(jax.vmap(lambda x, l: g(x, l, method)))
                t = time_fn(f, X, lam, repeats=cfg["repeats"])
                out[method] = np.asarray(f(X, lam))
                recs[method] = ctx.record(f"{case}/{quantity}/{method}", t, items=B, impl="lie_opt", case=case,
                                          quantity=quantity, method=method, batch=B, n=dyn.model.n, na=na)
                ctx.log(f"  {case:12s} {quantity:10s} {method:8s}: {fmt_s(t['run']['median'] / B)} per "
                        f"state, compile {t['compile_s']:.1f} s")
            recs["analytic"]["check_rel_err_vs_autodiff"] = rel_err(out["analytic"], out["autodiff"])
    return dict(what="jit(vmap(ClosedChainDynamics.torques_and_jacobian | contracted_hessian)) over "
                "`batch` states; per state = call / batch")


def models(cfg: dict) -> list[str]:
    return [f"case_{c}" for c in cfg["cases"]]
