"""lie_opt against MuJoCo (C: mj_inverse, mjd_inverseFD), MJX (jax.vmap(mjx.inverse) and
jax.hessian through it) and Pinocchio (rnea, computeRNEADerivatives) on planar_chain_n.

JAX: jit(vmap) over ``batch`` states, per state = call / batch. C/C++: a Python loop over the
first ``loop_states`` of those states (``fd_states`` for mjd_inverseFD), state copy-in included.
MuJoCo runs with constraints and contacts off (plain RNEA). Every peer is checked against lie_opt.
"""

from __future__ import annotations

import importlib

import jax
import jax.numpy as jnp
import numpy as np

from ..common import fmt_s, rel_err, states, time_fn, time_loop, xml_of
from .derivatives import pinocchio_rows, variants


def mujoco_rows(ctx, mujoco, mj, Q, QD, QDD, ref, cfg, **fields) -> None:
    n, d = Q.shape[1], mujoco.MjData(mj)
    dq, dv, da = (np.zeros((n, n)) for _ in range(3))

    def at_state(fn):
        def call(i):
            d.qpos[:], d.qvel[:], d.qacc[:] = Q[i], QD[i], QDD[i]
            fn()
        return call

    rows = (("id", "C", "mujoco.mj_inverse", cfg["loop_states"], at_state(lambda: mujoco.mj_inverse(mj, d)),
             lambda: d.qfrc_inverse.copy()),
            ("first", "finite differences", "mujoco.mjd_inverseFD (eps 1e-6, forward)", cfg["fd_states"],
             at_state(lambda: mujoco.mjd_inverseFD(mj, d, 1e-6, 0, dq, dv, da, None, None, None, None)),
             lambda: np.concatenate([dq.T, dv.T, da.T], axis=1)))  # MuJoCo's blocks are transposed
    for quantity, method, api, count, call, read in rows:
        k = min(20, len(Q))
        err = rel_err([(call(i), read())[1] for i in range(k)], ref[quantity][:k])
        t = time_loop(call, min(count, len(Q)), cfg["repeats"])
        ctx.record(f"mujoco/{quantity}/n{n}", t, impl="mujoco", method=method, quantity=quantity, n=n,
                   batch=1, dtype="float64 (C)", api=api, check_rel_err_vs_lie_opt=err, **fields)
        ctx.log(f"  n={n:3d} {api}: {fmt_s(t['run']['median'])} per call")


def mjx_rows(ctx, mjx, mj, J, ref, cfg, **fields) -> None:
    n, B = J[0].shape[1], J[0].shape[0]
    mx = mjx.put_model(mj)
    dx = mjx.make_data(mx)
    inv = lambda q, qd, qdd: mjx.inverse(mx, dx.replace(qpos=q, qvel=qd, qacc=qdd)).qfrc_inverse
    hess = lambda q, qd, qdd, lam: jax.hessian(
        lambda x: lam @ inv(x[:n], x[n : 2 * n], x[2 * n :]))(jnp.concatenate([q, qd, qdd]))
    for quantity, method, api, g in (
            ("id", "-", "jax.vmap(mjx.inverse)", lambda q, qd, qdd, lam: inv(q, qd, qdd)),
            ("contracted", "autodiff", "jax.vmap(jax.hessian(lam . mjx.inverse(...).qfrc_inverse))", hess)):
        f = jax.jit(jax.vmap(g))
        t = time_fn(f, *J, repeats=cfg["repeats"])
        err = rel_err(f(*J), ref[quantity])
        ctx.record(f"mjx/{quantity}/n{n}", t, items=B, impl="mjx", method=method, quantity=quantity, n=n,
                   batch=B, api=api, check_rel_err_vs_lie_opt=err, **fields)
        ctx.log(f"  n={n:3d} mjx {quantity:10s}: compile {t['compile_s']:.1f} s, "
                f"{fmt_s(t['run']['median'] / B)} per state (rel err {err:.1e})")


def optional(ctx, module: str, rows: str):
    try:
        return importlib.import_module(module)
    except Exception as e:  # noqa: BLE001 - a missing or broken peer only loses its rows
        ctx.note(f"{module} is not importable ({type(e).__name__}: {e}): {rows} rows skipped")


def run(cfg: dict, ctx) -> dict:
    mujoco = optional(ctx, "mujoco", "MuJoCo and MJX")
    mjx = mujoco and optional(ctx, "mujoco.mjx", "MJX")
    B = cfg["batch"]
    for n in cfg["ns"]:
        name = f"planar_chain_{n}"
        xml, model = xml_of(name), ctx.store.get(name)
        Q, QD, QDD, LAM = states(n, B, seed=200 + n)
        J = [jnp.asarray(a) for a in (Q, QD, QDD, LAM)]
        fns, ref = variants(model), {}
        for quantity in ("id", "first", "contracted"):
            f = jax.jit(jax.vmap(fns[quantity, "analytic"]))
            t = time_fn(f, *J, repeats=cfg["repeats"])
            ref[quantity] = np.asarray(f(*J))
            ctx.record(f"lie_opt/{quantity}/n{n}", t, items=B, impl="lie_opt", method="analytic",
                       quantity=quantity, n=n, batch=B, model=name)
            ctx.log(f"  n={n:3d} lie_opt {quantity:10s}: compile {t['compile_s']:.2f} s, "
                    f"{fmt_s(t['run']['median'] / B)} per state")
        if mujoco is not None:
            mj = mujoco.MjModel.from_xml_string(xml)
            mj.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(
                mujoco.mjtDisableBit.mjDSBL_CONTACT)
            mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER  # mjd_inverseFD refuses RK4
            mujoco_rows(ctx, mujoco, mj, Q, QD, QDD, ref, cfg, model=name)
            if mjx and n in cfg["mjx_ns"]:
                mjx_rows(ctx, mjx, mj, J, ref, cfg, model=name)
            elif mjx:
                ctx.note(f"MJX not run at n = {n} (mjx_ns = {cfg['mjx_ns']}): on a CPU it compiles "
                         "for minutes from n = 7 on")
        S = min(cfg["loop_states"], B)
        pinocchio_rows(ctx, xml, Q[:S], QD[:S], QDD[:S], ref, cfg["repeats"], model=name)
    return dict(what="JAX: jit(vmap) over `batch` states, per state = call / batch; C/C++: a Python "
                "loop over `loop_states` states, per call (Python call and state copy included)")


def models(cfg: dict) -> list[str]:
    return [f"planar_chain_{n}" for n in cfg["ns"]]
