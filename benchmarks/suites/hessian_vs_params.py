"""Time of the exact cost Hessian, ``jit(problem.cost_grad_hessian(theta, derivatives))`` (cost,
gradient and Hessian in one call), against the number of spline parameters P = (K - 6) n,
analytic against autodiff, with the log-log slope of time against P (the paper: linear, slope 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..common import fmt_s, problem, time_fn


def run(cfg: dict, ctx) -> dict:
    fits = []
    for name in cfg["models"]:
        for method in ("analytic", "autodiff"):
            points = []
            for K in cfg["control_points"]:
                prob = problem(ctx.store, name, K)
                theta = prob.initial_guess()
                theta = theta + 0.05 * jnp.sin(jnp.arange(theta.shape[0], dtype=theta.dtype))
                t = time_fn(jax.jit(lambda th: prob.cost_grad_hessian(th, method)), theta,
                            repeats=cfg["repeats"])
                ctx.record(f"{name}/{method}/K{K}", t, impl="lie_opt", method=method, model=name,
                           n=prob.num_coordinates, K=K, P=prob.num_params,
                           samples=int(prob.spline.nodes.shape[0]), batch=1)
                points.append(dict(P=prob.num_params, K=K, run_s=t["run"]["median"]))
                ctx.log(f"  {name:16s} {method:8s} K={K:3d} P={prob.num_params:4d}: compile "
                        f"{t['compile_s']:.2f} s, run {fmt_s(t['run']['median'])}")
            P, s = np.log([p["P"] for p in points]), np.log([p["run_s"] for p in points])
            slope = float(np.polyfit(P, s, 1)[0]) if len(points) > 1 else None
            fits.append(dict(model=name, method=method, slope_vs_P=slope, points=points))
            ctx.log(f"  {name} {method}: log-log slope of time vs P = {slope} (paper: 1)")
    return dict(fits=fits, what="jit(problem.cost_grad_hessian(theta, derivatives)), exact Hessian")


def models(cfg: dict) -> list[str]:
    return list(cfg["models"])
