"""Solves per second of ``lie_opt.solve_batch`` (Newton, analytic, fixed max_iter, random
start/goal pairs) against the batch size, on each of ``devices``: "default" (jax's default
device), "cpu" or "gpu" (that platform's first device), so that on a GPU host
``--set 'batch.devices=["gpu","cpu"]'`` measures both in one run; a CPU runs ``cpu_sizes[model]``
where the preset has them. ``slots``: the pool sizes to run at each batch size (None: the
vmapped batch; an int W runs ``solve_batch(..., slots=W)`` where W < B); a CPU runs
``cpu_slots`` where it is not None. Per-problem costs and
statuses are kept for ``compare``.
"""

from __future__ import annotations

import collections

import jax
import numpy as np

import lie_opt

from ..common import fmt_s, problem, time_fn


def run(cfg: dict, ctx) -> dict:
    gtol = cfg["gtol"][ctx.dtype]
    for where in cfg["devices"]:
        dev = jax.devices()[0] if where == "default" else jax.devices(where)[0]
        with jax.default_device(dev):
            for name in cfg["models"]:
                prob = problem(ctx.store, name, 9)
                n, lim = prob.num_coordinates, np.pi if name == "two_link" else 0.5
                sizes = cfg["sizes"]
                if dev.platform == "cpu" and name in cfg["cpu_sizes"]:
                    sizes = cfg["cpu_sizes"][name]
                    ctx.note(f"{name} on the CPU with batch sizes {sizes} (cpu_sizes; {cfg['sizes']} elsewhere)")
                slots = cfg.get("slots", [None])
                if dev.platform == "cpu" and cfg.get("cpu_slots") is not None:
                    slots = cfg["cpu_slots"]
                for B in sizes:
                    for W in slots:
                        if W is not None and W >= B:
                            continue
                        _one(cfg, ctx, prob, name, n, lim, B, W, gtol, dev, where)
    return dict(what="lie_opt.solve_batch(problem, starts, goals, method='newton', max_iter, gtol[dtype]) "
                "on each of `devices`; solves/s = B / median wall time of the call")


def _one(cfg, ctx, prob, name, n, lim, B, W, gtol, dev, where) -> None:
    """One batch size B (and pool size W, None: vmapped) on one device: time, record, log."""
    starts, goals = np.random.default_rng(1000 + B).uniform(-lim, lim, (2, B, n))
    call = lambda: lie_opt.solve_batch(prob, starts, goals, method="newton", max_iter=cfg["max_iter"],
                                       gtol=gtol, matmul_precision=cfg["matmul_precision"], slots=W)
    t = time_fn(call, repeats=cfg["repeats"], budget_s=30.0, min_repeat_s=0.0)
    res = call()
    it, codes = np.asarray(res.iterations), [int(s) for s in np.asarray(res.status)]
    statuses = dict(collections.Counter(lie_opt.Status(s).name for s in codes))
    run_s = t["run"]
    pool = "" if W is None else f"/W{W}"
    ctx.record(f"{name}/B{B}/{dev.platform}{pool}", t, items=B, impl="lie_opt", method="newton",
               derivatives="analytic", model=name, n=n, batch=B, slots=W, max_iter=cfg["max_iter"],
               gtol=gtol, matmul_precision=cfg["matmul_precision"],
               solves_per_s=B / run_s["median"], solves_per_s_range=[B / run_s["max"], B / run_s["min"]],
               iterations_median=float(np.median(it)), iterations_mean=float(np.mean(it)),
               iterations_max=int(it.max()), statuses=statuses,
               devices=sorted(map(str, res.cost.devices())), platform=dev.platform, device_requested=where,
               costs=[float(f"{c:.9g}") for c in np.asarray(res.cost, np.float64)], status_codes=codes)
    ctx.log(f"  {name:16s} {dev.platform:4s} B={B:5d}{'' if W is None else f' slots={W}'}: compile "
            f"{t['compile_s']:.1f} s, run {fmt_s(run_s['median'])} = {B / run_s['median']:,.0f} solves/s; "
            f"iterations median {np.median(it):.0f} max {it.max()}; {statuses}")


def models(cfg: dict) -> list[str]:
    return list(cfg["models"])
