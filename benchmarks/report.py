"""Markdown tables (``table``, headline.md), figures (``plot``) and run comparisons (``compare``)
from a results folder's JSON files. Needs neither jax nor mujoco (matplotlib for ``plot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import fmt_s, read_json

RESULT_FILES = ("derivatives", "closed_derivatives", "peers", "hessian_vs_params", "solves", "batch")


def load(folder) -> dict:
    return {name: read_json(p) for name in RESULT_FILES + ("meta",)
            if (p := Path(folder) / f"{name}.json").is_file()}


def _med(r, per_item=True):
    return None if r is None else r["per_item" if per_item else "run"]["median"]


def _ratio(a, b):
    return "-" if a is None or b is None or b == 0 else f"{a / b:.2f}x"


def _bytes(b: float) -> str:
    return next((f"{b / f:.3g} {u}" for u, f in (("MiB", 2**20), ("KiB", 2**10)) if b >= f), f"{b:.0f} B")


def _table(title: str, header: list[str], rows: list[list], intro: str = "") -> list[str]:
    return [f"## {title}", "", *([intro, ""] if intro else []), "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header), *("| " + " | ".join(map(str, r)) + " |" for r in rows), ""]


def _fastest(recs, **match):
    c = [r for r in recs if all(r.get(k) == v for k, v in match.items())]
    return min(c, key=_med) if c else None


# ------------------------------------------------------------------------------ tables
def derivatives_table(d: dict) -> list[str]:
    recs, cfg = d["records"], d.get("config", {})
    rows, compile_, memory = [], [], []
    for model, n, label in _models(recs):
        pick = lambda q, m, n: _fastest(recs, quantity=q, method=m, n=n, impl="lie_opt", **_match(model))
        row = [label, fmt_s(_med(pick("id", "analytic", n)))]
        for q in ("first", "second", "contracted"):
            a, b = _med(pick(q, "analytic", n)), _med(pick(q, "autodiff", n))
            row += [fmt_s(a), fmt_s(b), _ratio(b, a)]
        rows.append(row + [fmt_s(_med(_fastest(recs, quantity="first", impl="pinocchio", n=n, **_match(model))))])
        a, b = pick("contracted", "analytic", n), pick("contracted", "autodiff", n)
        if a and b and a.get("compile_s") and b.get("compile_s"):
            compile_.append(f"{_label(label)}: {a['compile_s']:.1f} s / {b['compile_s']:.1f} s")
        per = lambda r: r and r.get("memory") and r["memory"]["peak_bytes"] / r["batch"]
        cells = [f"{q} {_bytes(per(pick(q, 'analytic', n)))} / {_bytes(per(pick(q, 'autodiff', n)))}"
                 for q in ("first", "second", "contracted") if per(pick(q, "analytic", n)) and per(pick(q, "autodiff", n))]
        memory += [f"{_label(label)}: " + ", ".join(cells)] if cells else []
    floor = next((r for r in recs if r.get("quantity") == "dispatch_floor"), None)
    model = cfg.get("model") or (cfg.get("delegate") or {}).get("model", "random")
    robots = ", ".join(cfg.get("robots") or ())
    out = _table(f"Derivatives per state ({model} chains{', ' + robots if robots else ''})",
                 ["n", "ID", "first analytic", "first autodiff", "ratio", "second analytic", "second autodiff",
                  "ratio", "contracted analytic", "contracted autodiff", "ratio", "Pinocchio first (C++)"], rows,
                 "jit(vmap) over a batch of states, time per state (median); autodiff = the fastest of its "
                 "variants and walks (named in derivatives.json); ratio = autodiff / analytic."
                 + (f" Dispatch floor (a trivial jitted call): {fmt_s(_med(floor, False))}." if floor else ""))
    if compile_:
        out += ["Compile time of the contracted Hessian, analytic / autodiff: " + "; ".join(compile_) + ".", ""]
    if memory:
        out += ["Peak memory per state (XLA buffer assignment: arguments + outputs + temporaries, divided by "
                "the batch), analytic / autodiff: " + "; ".join(memory) + ".", ""]
    return out + pinocchio_table(d)


def _models(recs: list[dict]) -> list[tuple[str | None, int, int | str]]:
    """(model, n, row label) of a derivatives run's models in their order: n for a chain, else
    the model's name and n; records without a model name (older runs) are keyed by n alone."""
    out: dict = {}
    for r in recs:
        if not r.get("n"):
            continue
        model = r.get("model")
        key = model if model is not None else r["n"]
        if key not in out:
            chain = model is None or model.endswith(f"_chain_{r['n']}")
            out[key] = (model, r["n"], r["n"] if chain else f"{model} (n = {r['n']})")
    return list(out.values())


def _label(label: int | str) -> str:
    """``n=7`` for a chain's row label, the label itself for a named model."""
    return f"n={label}" if isinstance(label, int) else str(label)


def _match(model: str | None) -> dict:
    """The record fields that select ``model`` (none for records without a model name)."""
    return {} if model is None else dict(model=model)


def pinocchio_table(d: dict) -> list[str]:
    """lie_opt's analytic passes (vmapped; in chunks where the run has them) against Pinocchio's
    C++ loop, per state; "-" where a row was not measured."""
    recs = d["records"]
    rows = []
    for model, n, label in _models(recs):
        get = lambda **m: _med(_fastest(recs, n=n, **_match(model), **m))
        cpp = lambda api: get(impl="pinocchio", method="C++ loop", api=f"pinocchio::{api}")
        row = [label]
        for q, api in (("id", "rnea"), ("first", "computeRNEADerivatives"), ("contracted", None)):
            a, c = get(impl="lie_opt", quantity=q, method="analytic"), get(impl="lie_opt", quantity=q, method="analytic, chunked")
            p = cpp(api or "ComputeRNEASecondOrderDerivatives")
            best = min((x for x in (a, c) if x is not None), default=None)
            row += [fmt_s(a), fmt_s(c), fmt_s(p), _ratio(best, p)]
        rows.append(row)
    if not any(r[3] != "-" for r in rows):
        return []
    return _table("lie_opt against Pinocchio's C++ (per state)",
                  ["model", "ID vmap", "ID chunks", "Pinocchio rnea", "ratio", "first vmap", "first chunks",
                   "Pinocchio computeRNEADerivatives", "ratio", "contracted vmap", "contracted chunks",
                   "Pinocchio ComputeRNEASecondOrderDerivatives (full tensor)", "ratio"], rows,
                  "lie_opt: jit(vmap) over the batch, and mapped over chunks of states (jax.lax.map "
                  "batch_size) where the run has them; Pinocchio: a C++ loop over the same states. "
                  "ratio = lie_opt's faster form / Pinocchio (below 1: lie_opt is faster).")


def closed_table(c) -> list[str]:
    recs = {(r["case"], r["quantity"], r["method"]): r for r in c["records"]}
    cell = lambda r: "-" if r is None else f"{fmt_s(_med(r))} ({r['compile_s']:.1f} s)"
    rows = []
    for (case, q, method), a in recs.items():
        if method == "analytic":
            d, err = recs.get((case, q, "autodiff")), a.get("check_rel_err_vs_autodiff")
            rows.append([case, f"{a['n']} / {a['na']}", q, cell(a), cell(d), _ratio(_med(d), _med(a)),
                         "-" if err is None else f"{err:.1e}"])
    return _table("Closed-chain derivatives (per state, jit(vmap); compile time in brackets)",
                  ["case", "n / na", "quantity", "analytic", "autodiff", "autodiff / analytic", "max rel. diff"], rows)


def peers_table(p) -> list[str]:
    recs = p["records"]
    get = lambda impl, q, n: q and next((r for r in recs if (r["impl"], r["quantity"], r["n"]) == (impl, q, n)), None)
    err = lambda r: "" if r is None or r.get("check_rel_err_vs_lie_opt") is None else f" [{r['check_rel_err_vs_lie_opt']:.0e}]"
    labels = {"id": "ID", "first": "first derivatives (MuJoCo: mjd_inverseFD)",
              "contracted": "lam . d2tau/dx2 (MJX: jax.hessian)"}
    rows = []
    for n in sorted({r["n"] for r in recs}):
        for q, peer_q in (("id", ("id", "id", "id")), ("first", (None, "first", "first")),
                          ("contracted", ("contracted", None, None))):
            lo, row = _med(get("lie_opt", q, n)), [n, labels[q], fmt_s(_med(get("lie_opt", q, n)))]
            for impl, pq in zip(("mjx", "mujoco", "pinocchio"), peer_q):
                r = get(impl, pq, n)
                row += [fmt_s(_med(r)) + err(r), _ratio(_med(r), lo)]
            rows.append(row)
    out = _table("lie_opt vs peers, per state (ratio = peer time / lie_opt vmapped time; > 1: lie_opt faster)",
                 ["n", "quantity", "lie_opt vmap", "MJX vmap", "ratio", "MuJoCo C", "ratio", "Pinocchio", "ratio"],
                 rows, f"JAX columns: jit(vmap) over {p.get('config', {}).get('batch')} states, time per state. "
                 "C/C++ columns: one call per state in a Python loop (state copy-in included). MuJoCo with "
                 "constraints/contacts off (plain RNEA). Max relative error vs lie_opt in brackets.")
    comp = [f"{r['impl']} {r['quantity']} n={r['n']}: {r['compile_s']:.1f} s" for r in recs if r["impl"] in ("lie_opt", "mjx")]
    return out + (["Compile times (jit of the vmapped function): " + ", ".join(comp), ""] if comp else [])


def hessian_table(h) -> list[str]:
    rows = []
    for f in h["fits"]:
        pts = f["points"]
        other = next((g for g in h["fits"] if g["model"] == f["model"] and g["method"] != f["method"]), None)
        ratio = _ratio(other["points"][-1]["run_s"], pts[-1]["run_s"]) if other and f["method"] == "analytic" else "-"
        slope = "-" if f["slope_vs_P"] is None else f"{f['slope_vs_P']:.2f}"
        rows.append([f["model"], f["method"], f"{pts[0]['P']}-{pts[-1]['P']} (K {pts[0]['K']}-{pts[-1]['K']})",
                     fmt_s(pts[0]["run_s"]), fmt_s(pts[-1]["run_s"]), slope, ratio])
    return _table("Cost Hessian time vs number of spline parameters P (cost_grad_hessian, exact)",
                  ["model", "method", "P range", "time at smallest P", "time at largest P",
                   "log-log slope (paper: 1)", "autodiff / analytic at largest P"], rows)


def solves_table(s) -> list[str]:
    recs, rows = s["records"], []
    for r in recs:
        other = next((o for o in recs if (o["case"], o["method"], o["derivatives"]) == (r["case"], r["method"], "autodiff")), None)
        rows.append([r["case"], r["method"], r["derivatives"], f"{r['iterations']} (max {r['max_iter']})",
                     r.get("paper_note") or "-", r["status"], f"{r['cost']:.6g}", f"{r['compile_s']:.1f} s",
                     fmt_s(_med(r, False)), _ratio(_med(other, False), _med(r, False)) if r["derivatives"] == "analytic" else ""])
    return _table("Solves (the paper's Table I; time after compilation, median)",
                  ["case", "method", "derivatives", "iterations", "paper", "status", "final cost", "compile", "run",
                   "autodiff / analytic run"], rows)


def batch_table(b) -> list[str]:
    rows = [[r["model"], (r.get("devices") or ["-"])[0], r["batch"], r.get("slots") or "-",
             f"{r['solves_per_s']:,.0f} ({r['solves_per_s_range'][0]:,.0f}-{r['solves_per_s_range'][1]:,.0f})",
             fmt_s(_med(r, False)), f"{r['compile_s']:.1f} s",
             f"{r['iterations_median']:.0f} / {r['iterations_max']} (max_iter {r['max_iter']})",
             ", ".join(f"{k} {v}" for k, v in r["statuses"].items())] for r in b["records"]]
    return _table("Batch solves (solve_batch, Newton, analytic, fixed max_iter)",
                  ["model", "device", "batch", "slots", "solves/s (median; range)", "wall per call", "compile",
                   "iterations median / max", "statuses"], rows)


TABLES = dict(derivatives=derivatives_table, closed_derivatives=closed_table, peers=peers_table,
              hessian_vs_params=hessian_table, solves=solves_table, batch=batch_table)


def headline(folder) -> str:
    D = load(folder)
    meta = D.get("meta", {})
    m = meta.get("machine") or next((v["machine"] for v in D.values() if v.get("machine")), {})
    lines = [f"# Benchmarks: {folder}", ""]
    if m:
        lines += [f"Machine: {m.get('cpu', m.get('cpu_model'))} ({m.get('cores', m.get('cpu_count'))} cores), "
                  f"{m.get('platform')}; jax {m.get('jax')}, backend {m.get('backend')} ({m.get('device_kind')}); "
                  f"dtype {meta.get('dtype', '?')}; suite {meta.get('suite', '?')}; commit "
                  f"{str(m.get('git_commit'))[:10]}{' (dirty tree)' if m.get('git_dirty') else ''}.",
                  "Load average (1, 5, 15 min) at the start of each suite: " + "; ".join(
                      f"{k} {v['load_average_start']}" for k, v in D.items() if v.get("load_average_start"))
                  + f"; at the end: {meta.get('load_average_end')}."]
        if meta.get("suites"):
            lines.append("Wall time per suite: " + ", ".join(f"{k} {v['wall_s']:.0f} s" for k, v in meta["suites"].items())
                         + f"; total {meta.get('wall_s', 0):.0f} s.")
        lines.append("")
    for name, table in TABLES.items():
        if D.get(name, {}).get("records") and (name != "hessian_vs_params" or D[name].get("fits")):
            lines += table(D[name])
    notes = [n if n.startswith(k) else f"{k}: {n}" for k, v in D.items() for n in v.get("notes") or []
             if k != "meta"]
    notes += [f"{k}: ERROR {v['error']}" for k, v in D.items() if k != "meta" and v.get("error")]
    lines += ["## Notes and skips", "", *(f"- {n}" for n in notes), ""] if notes else []
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ figures
STYLES = dict(analytic="o-", autodiff="s--", lie_opt="o-", mjx="s--", mujoco="^-.", pinocchio="d:")


def plot(folder) -> list[str]:
    """derivatives.png, peers.png (time per state vs n, per quantity), hessian_vs_params.png,
    batch.png and headline.md into ``folder``; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder, D, made = Path(folder), load(folder), []
    slope = lambda xs, ys: float(np.polyfit(np.log(xs), np.log(ys), 1)[0]) if len(xs) > 1 else float("nan")

    def finish(fig, axes, name, **labels):
        for ax in axes:
            ax.set(**labels)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(folder / name, dpi=110)
        plt.close(fig)
        made.append(name)

    def per_n(name, quantities, series):  # a panel per quantity, a line per series (fastest at each n)
        recs = [r for r in D[name]["records"] if r.get("n")]
        fig, axes = plt.subplots(1, len(quantities), figsize=(4.5 * len(quantities), 4.5))
        for ax, q in zip(axes, quantities):
            for label, style in STYLES.items():
                best = {}
                for r in (r for r in recs if r["quantity"] == q and series(r) == label):
                    best[r["n"]] = min(best.get(r["n"], np.inf), _med(r))
                if best:
                    xs, ys = zip(*sorted(best.items()))
                    ax.loglog(xs, ys, style, label=f"{label} (slope {slope(xs, ys):.2f})")
            ns = sorted({r["n"] for r in recs})
            ax.set_xticks(ns, [str(v) for v in ns])
            ax.minorticks_off()
            ax.set_title(f"{q}: time per state")
        finish(fig, axes, f"{name}.png", xlabel="n (joints)", ylabel="seconds")

    if D.get("derivatives", {}).get("records"):
        per_n("derivatives", ("id", "first", "second", "contracted"),
              lambda r: r["method"] if r["impl"] == "lie_opt" else r["impl"])
    if D.get("peers", {}).get("records"):
        per_n("peers", ("id", "first", "contracted"), lambda r: r["impl"])
    if D.get("hessian_vs_params", {}).get("fits"):
        fig, ax = plt.subplots(figsize=(7, 5))
        for f in D["hessian_vs_params"]["fits"]:
            xs, ys = [p["P"] for p in f["points"]], [p["run_s"] for p in f["points"]]
            ax.loglog(xs, ys, STYLES[f["method"]], label=f"{f['model']} {f['method']} (slope {slope(xs, ys):.2f})")
        p0 = D["hessian_vs_params"]["fits"][0]["points"]
        xs = np.array([p["P"] for p in p0], float)
        ax.loglog(xs, p0[0]["run_s"] * xs / xs[0], ":", color="gray", label="slope 1 (paper)")
        finish(fig, [ax], "hessian_vs_params.png", xlabel="number of spline parameters P",
               ylabel="seconds per cost + gradient + Hessian", title="Cost Hessian time vs spline parameters")
    if D.get("batch", {}).get("records"):
        recs, (fig, ax) = D["batch"]["records"], plt.subplots(figsize=(7, 5))
        curve = lambda r: (r["model"], r.get("platform", ""), f"slots {r['slots']}" if r.get("slots") else "")
        for key in sorted({curve(r) for r in recs}):
            pts = sorted((r["batch"], r["solves_per_s"], *r["solves_per_s_range"]) for r in recs
                         if curve(r) == key)
            xs, ys, lo, hi = map(np.array, zip(*pts))
            ax.errorbar(xs, ys, yerr=[ys - lo, hi - ys], fmt="o-", capsize=3, label=" ".join(filter(None, key)))
        m = D["batch"].get("machine") or {}
        finish(fig, [ax], "batch.png", xscale="log", yscale="log", xlabel="batch size", ylabel="solves per second",
               title=f"solve_batch throughput ({m.get('backend')}: {m.get('device_kind')})")
    (folder / "headline.md").write_text(headline(folder))
    return made + ["headline.md"]


# ------------------------------------------------------------------------------ compare
def compare(folders) -> str:
    """Batch throughput of several runs side by side (the first is the reference), and the
    per-problem agreement of their optimal costs (same seeds, so the same problems everywhere)."""
    runs = []
    for f in folders:
        b = load(f).get("batch")
        if not b or not b.get("records"):
            raise SystemExit(f"compare: {f} has no batch results")
        label = f"{Path(f).name} ({(b.get('machine') or {}).get('device_kind')}, {b.get('dtype')})"
        platforms = sorted({r.get("platform") for r in b["records"]}, key=str)
        for pf in platforms:  # a run on several devices (batch.devices) gives one column each
            runs.append((label + (f" on {pf}" if len(platforms) > 1 else ""),
                         {(r["model"], r["batch"], str(r.get("slots") or "-")): r for r in b["records"]
                          if r.get("platform") == pf}))
    ref_label, ref = runs[0]
    rows = []
    for key in sorted(set().union(*(r.keys() for _, r in runs))):
        cells = [f"{r[key]['solves_per_s']:,.0f}" + (f" ({r[key]['solves_per_s'] / ref[key]['solves_per_s']:.2f}x)"
                                                     if r is not ref and key in ref else "")
                 if key in r else "-" for _, r in runs]
        rows.append([*key, *cells])
    agree = []
    for label, recs in runs[1:]:
        for key, r in sorted(recs.items()):
            a = ref.get(key)
            if a is None or "costs" not in r or "costs" not in a:
                continue
            ca, cb = np.asarray(a["costs"]), np.asarray(r["costs"])
            rel = np.abs(cb - ca) / np.maximum(np.abs(ca), 1e-300)
            both = (np.asarray(a["status_codes"]) == 0) & (np.asarray(r["status_codes"]) == 0)
            agree.append([label, *key, f"{np.median(rel):.1e}", f"{rel.max():.1e}",
                          f"{rel[both].max():.1e} ({both.sum()})" if both.any() else "-",
                          ", ".join(f"{k} {v}" for k, v in r["statuses"].items())])
    return "\n".join(_table(f"Batch solves/s side by side (reference: {ref_label})",
                            ["model", "batch", "slots", *(lbl for lbl, _ in runs)], rows)
                     + _table("Optimal costs against the reference", ["run", "model", "batch", "slots", "median", "max",
                                                                       "max over converged", "statuses"], agree,
                              "Relative difference problem by problem; converged = both runs CONVERGED.")) + "\n"
