"""The paper's Table I: iterations, status, final cost, compile time and time per solve after
compilation of ``lie_opt.solve`` with steepest descent, BFGS and Newton, analytic against
autodiff derivatives, on the case studies, with the paper's figures alongside."""

from __future__ import annotations

import lie_opt

from ..common import case_problem, fmt_s, time_fn

# The paper's Table I (Lee et al. 2005); cases and methods it does not report are absent.
PAPER = {"two_link": {"newton": dict(iterations=13, note="~13 iterations"),
                      "steepest_descent": dict(iterations=229, note="not converged after 229")},
         "closed_chain": {"newton": dict(iterations=7, note="7 iterations")},
         "rower": {"bfgs": dict(iterations=38, note="38 iterations")}}
MAX_ITER = dict(steepest_descent=300, bfgs=200, newton=200)
SD_MAX_ITER = {"two_link": 229}  # the paper's cut-off for steepest descent on the two-link arm


def run(cfg: dict, ctx) -> dict:
    for case in cfg["cases"]:
        prob = case_problem(ctx.store, case)
        for method in ("steepest_descent", "bfgs", "newton"):
            max_iter = SD_MAX_ITER.get(case, MAX_ITER[method]) if method == "steepest_descent" else MAX_ITER[method]
            paper = PAPER.get(case, {}).get(method, {})
            for derivs in ("analytic", "autodiff"):
                call = lambda: lie_opt.solve(prob, method=method, derivatives=derivs, max_iter=max_iter, throw=False)
                t = time_fn(call, repeats=cfg["repeats"], budget_s=20.0, min_repeat_s=0.0)
                r = call()
                rec = ctx.record(f"{case}/{method}/{derivs}", t, impl="lie_opt", method=method, derivatives=derivs,
                                 case=case, batch=1, P=prob.num_params, max_iter=max_iter,
                                 iterations=int(r.iterations), status=lie_opt.Status(int(r.status)).name,
                                 cost=float(r.cost), grad_norm=float(r.grad_norm),
                                 paper_iterations=paper.get("iterations"), paper_note=paper.get("note"))
                ctx.log(f"  {case:12s} {method:16s} {derivs:8s} it {rec['iterations']:4d} {rec['status']:15s} "
                        f"cost {rec['cost']:.6g} compile {t['compile_s']:.1f} s run {fmt_s(t['run']['median'])}"
                        + (f"  (paper: {paper['note']})" if paper else ""))
    return dict(what="lie_opt.solve(...) wall time incl. dispatch; compile_s = first call "
                "(trace + compile + solve)")


def models(cfg: dict) -> list[str]:
    return [f"case_{c}" for c in cfg["cases"]]
