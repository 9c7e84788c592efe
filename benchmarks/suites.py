"""The benchmark suites. Each ``run_<suite>(cfg, ctx)`` returns a dict
``{"config": ..., "records": [...], "notes": [...]}`` that ``python -m benchmarks run`` writes to
``DIR/<suite>.json`` (with the machine block). A record is one timed figure:

    suite, name, impl (lie_opt | mujoco | mjx | pinocchio), method (analytic | autodiff | ...),
    case / n / K / P / batch ..., compile_s, run (median, min, max, q1, q3, iqr, samples: seconds
    per call), per_item (the same per state or per solve), repeats, number, env (machine, device
    kind, backend, jax, dtype, load1), and suite-specific fields (checks, iterations, ...).

jax is imported lazily inside the suites (after :func:`benchmarks.common.setup_jax`); mujoco and
pinocchio only inside the peers suite (and in the model store when building from MJCF).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from .common import QUICK_CHAIN, REPO, env_tag, per_item, read_json, time_fn, time_loop, xml_of

SUITES = ("derivatives", "closed_derivatives", "peers", "hessian_vs_params", "solves", "batch")

# Relative gradient tolerance of the batch solves per dtype: float32 cannot reach 1e-8 relative
# (eps = 1.2e-7, and the cost is a sum of ~100 squared torques), so it stops at 1e-4.
BATCH_GTOL = dict(float64=1e-8, float32=1e-4)

# Per-suite settings of the two presets. quick is sized to finish in < 10 min on a 2-core CPU.
PRESETS = {
    "quick": dict(
        # delegate: bench_derivatives.py's flags (its --quick settings: 3 repeats, batch 256,
        # autodiff tensors up to n = 14, autodiff also traced unrolled up to n = 7)
        # delegate: bench_derivatives.py's flags. Trimmed for the 10-minute budget: autodiff is
        # also traced unrolled only at n = 2 (lax.scan was faster for every autodiff variant but
        # jacfwd(jacfwd) at n = 7, within 20 %), and the autodiff full tensors stop at n = 7
        # (at n = 14 they cost ~3 min here: 47-108 ms per state, 26-33 s compiles).
        derivatives=dict(ns=[2, 7, 14], repeats=7, delegate=dict(
            model="random", batch=256, repeats=3, second_budget=1e9, max_loop_autodiff=2,
            max_autodiff_tensor=7, no_pinocchio=False)),
        closed_derivatives=dict(cases=["closed_chain", "rower"], batch=256, repeats=5),
        peers=dict(ns=[2, 7, 14], mjx_ns=[2], batch=1024, loop_states=500, fd_states=200,
                   repeats=5),
        hessian_vs_params=dict(models=["two_link", f"random_chain_{QUICK_CHAIN}"],
                               control_points=[8, 16, 40], repeats=5),
        solves=dict(cases=["two_link"], repeats=5),
        # On the CPU the 7-joint chain runs 1, 16, 64 (B = 256 took 17 s a call and B = 1024
        # ~60 s here, ~2 and ~4 min with compile and 3 repeats); on a GPU (--device gpu) both
        # models run 1, 64, 1024.
        batch=dict(models=["two_link", f"random_chain_{QUICK_CHAIN}"], sizes=[1, 64, 1024],
                   cpu_sizes={f"random_chain_{QUICK_CHAIN}": [1, 16, 64]}, max_iter=20, repeats=3,
                   gtol=BATCH_GTOL, matmul_precision="float32", devices=["default"]),
    ),
    "full": dict(
        derivatives=dict(ns=[2, 4, 7, 14, 28, 64], repeats=9, delegate=dict(
            model="random", batch=1024, repeats=7, second_budget=1e9, max_loop_autodiff=14,
            max_autodiff_tensor=28, no_pinocchio=False)),
        closed_derivatives=dict(cases=["closed_chain", "rower"], batch=1024, repeats=7),
        peers=dict(ns=[2, 7, 14, 28], mjx_ns=[2, 7], batch=1024, loop_states=2000, fd_states=500,
                   repeats=7),
        hessian_vs_params=dict(models=["two_link", f"random_chain_{QUICK_CHAIN}"],
                               control_points=[8, 12, 16, 20, 24, 28, 32, 36, 40], repeats=7),
        solves=dict(cases=["two_link", "closed_chain", "rower"], repeats=5),
        # cpu_sizes: what the CPU side of --set 'batch.devices=["gpu","cpu"]' runs (the CPU's
        # throughput is flat or falling beyond B = 16; the 7-joint chain at B = 4096 would take
        # ~5 min a call there).
        batch=dict(models=["two_link", f"random_chain_{QUICK_CHAIN}"],
                   sizes=[1, 16, 256, 1024, 4096],
                   cpu_sizes={"two_link": [1, 16, 256, 1024],
                              f"random_chain_{QUICK_CHAIN}": [1, 16, 256]},
                   max_iter=20, repeats=3, gtol=BATCH_GTOL, matmul_precision="float32",
                   devices=["default"]),
    ),
}

# The paper's Table I figures that the brief quotes (Lee et al. 2005); None = not quoted.
PAPER = {
    "two_link": {"newton": dict(iterations=13, note="~13 iterations"),
                 "steepest_descent": dict(iterations=229, note="not converged after 229")},
    "closed_chain": {"newton": dict(iterations=7, note="7 iterations")},
    "rower": {"bfgs": dict(iterations=38, note="38 iterations")},
}
SD_MAX_ITER = {"two_link": 229}  # the paper's cut-off; other cases use the CLI default (300)
DEFAULT_MAX_ITER = {"newton": 200, "bfgs": 200, "steepest_descent": 300}


@dataclass
class Context:
    store: object  # benchmarks.common.ModelStore
    dtype: str
    device: str
    log: callable = print
    notes: list = field(default_factory=list)


def _rec(ctx: Context, suite: str, name: str, timing: dict | None, items: int = 1, **fields) -> dict:
    r = dict(suite=suite, name=name, **fields)
    if timing is not None:
        r.update(compile_s=timing["compile_s"], first_call_s=timing.get("first_call_s"),
                 run=timing["run"], per_item=per_item(timing, items), items_per_call=items,
                 repeats=timing["repeats"], number=timing["number"], memory=timing.get("memory"))
    r["env"] = env_tag(fields.get("dtype", ctx.dtype))
    return r


def _fmt_s(s):
    if s is None:
        return "-"
    for unit, f in (("s", 1), ("ms", 1e3), ("us", 1e6)):
        if s * f >= 1 or unit == "us":
            return f"{s * f:.3g} {unit}"


def _rel_err(a, b):
    import numpy as np

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b)) / max(1e-300, float(np.max(np.abs(b)))))


def _states(n: int, count: int, seed: int):
    import numpy as np

    rng = np.random.default_rng(seed)
    return {k: rng.uniform(-1.0, 1.0, (count, n)) for k in ("q", "qd", "qdd", "lam")}


# ============================================================================== derivatives
DERIV_QUANTITIES = ("id", "first", "second", "contracted")


def _deriv_fns(model):
    """(quantity, method) -> f(q, qd, qdd, lam) for one state."""
    import jax.numpy as jnp

    import lie_opt
    from lie_opt import autodiff as A
    from lie_opt import derivatives as D

    return {
        ("id", "analytic"): lambda q, qd, qdd, lam: lie_opt.inverse_dynamics(model, q, qd, qdd),
        ("first", "analytic"): lambda q, qd, qdd, lam: D.first_order(model, q, qd, qdd)[1],
        ("first", "autodiff"): lambda q, qd, qdd, lam: jnp.concatenate(
            A.inverse_dynamics_derivatives_autodiff(model, q, qd, qdd), axis=1),
        ("second", "analytic"): lambda q, qd, qdd, lam: D.inverse_dynamics_second_derivatives(
            model, q, qd, qdd),
        ("second", "autodiff"): lambda q, qd, qdd, lam: A.inverse_dynamics_second_derivatives_autodiff(
            model, q, qd, qdd),
        ("contracted", "analytic"): lambda q, qd, qdd, lam: D.inverse_dynamics_contracted_hessian(
            model, q, qd, qdd, lam),
        ("contracted", "autodiff"): lambda q, qd, qdd, lam: A.inverse_dynamics_contracted_hessian_autodiff(
            model, q, qd, qdd, lam),
    }


# bench_derivatives.py row name -> (quantity, method) in this package's records
_BD_NAMES = {
    "id": ("id", "analytic"), "first": ("first", "analytic"), "jacfwd": ("first", "autodiff"),
    "jacrev": ("first", "autodiff"), "full": ("second", "analytic"), "hessian": ("second", "autodiff"),
    "fwdfwd": ("second", "autodiff"), "contracted": ("contracted", "analytic"),
    "hessian_lam": ("contracted", "autodiff"), "pin_rnea": ("id", "pinocchio"),
    "pin_derivatives": ("first", "pinocchio"),
}


def _bd_record(row: dict, ctx: Context, source: str) -> dict:
    """One bench_derivatives.py row (us per state) as a record of this package (seconds)."""
    quantity, method = _BD_NAMES.get(row["name"], (row["name"], row.get("implementation")))
    B = int(row["batch"])
    us = {k: row[f"us_per_state_{k}"] * 1e-6 for k in ("median", "min", "max")}
    impl = "pinocchio" if row["name"].startswith("pin_") else "lie_opt"
    return dict(suite="derivatives", name=f"{row['name']}/{row['walk']}/n{row['n']}", impl=impl,
                method=method, quantity=quantity, variant=row.get("implementation"),
                walk=row.get("walk"), n=row["n"], batch=B, compile_s=row.get("compile_s"),
                per_item=us, run={k: v * B for k, v in us.items()}, items_per_call=B,
                repeats=row.get("repeats"), number=1, source=source, memory=row.get("memory"),
                **{k: v for k, v in row.items() if k.startswith("max_abs_diff")},
                env=env_tag(ctx.dtype))


def _delegate_derivatives(cfg: dict, ctx: Context):
    """Use benchmarks/bench_derivatives.py (the colleague's per-state derivative benchmark).

    In-process through its ``bench_size(n, args)`` (args: an argparse.Namespace with its flags,
    taken from ``cfg["delegate"]``) when it has one; else as a subprocess with ``--out`` and
    ``--sizes`` (plus ``--quick`` for the quick preset), its JSON folded in. It builds its models
    from MJCF and enables float64 at import, so it is used only with mujoco present and
    --dtype float64; otherwise the built-in implementation runs (same quantities), with a note.
    Returns a result dict, or None.
    """
    path = REPO / "benchmarks" / "bench_derivatives.py"
    if not path.is_file():
        ctx.notes.append("derivatives: benchmarks/bench_derivatives.py is not present; the built-in "
                         "implementation (ID / first / second / contracted, analytic vs autodiff, "
                         "per state) ran instead")
        return None
    if ctx.dtype != "float64":
        ctx.notes.append("derivatives: bench_derivatives.py is float64-only (it enables "
                         "jax_enable_x64 at import); the built-in implementation ran in float32")
        return None
    if importlib.util.find_spec("mujoco") is None:
        ctx.notes.append("derivatives: bench_derivatives.py builds its models from MJCF and mujoco "
                         "is not installed; the built-in implementation ran on the stored models")
        return None
    dargs = dict(cfg.get("delegate", {}))
    try:
        mod = importlib.import_module("benchmarks.bench_derivatives")
        bench_size = getattr(mod, "bench_size", None)
    except Exception as e:  # a half-finished script must not stop the run
        ctx.notes.append(f"derivatives: importing bench_derivatives failed ({type(e).__name__}: "
                         f"{e}); built-in implementation used")
        return None
    if callable(bench_size) and list(inspect.signature(bench_size).parameters)[:1] == ["n"]:
        ns = argparse.Namespace(**dargs)
        rows = []
        try:
            for n in cfg["ns"]:
                ctx.log(f"  bench_derivatives.bench_size({n}, {ns})")
                rows += bench_size(n, ns)
        except (AttributeError, TypeError) as e:  # its flags changed: fall back to the CLI
            ctx.notes.append(f"derivatives: bench_size(n, args) failed ({type(e).__name__}: {e}); "
                             "running bench_derivatives.py as a subprocess instead")
        else:
            table = mod.markdown(rows, cfg["ns"]) if hasattr(mod, "markdown") else None
            src = "bench_derivatives.bench_size (in-process)"
            return dict(config=dict(cfg, source=src, timing="jit(vmap) over `batch` states; "
                                    "per state = call / batch"),
                        records=[_bd_record(r, ctx, src) for r in rows],
                        delegated=dict(rows=rows, table_markdown=table))
    try:
        help_text = subprocess.run([sys.executable, str(path), "--help"], capture_output=True,
                                   text=True, timeout=300, cwd=REPO).stdout
    except subprocess.SubprocessError as e:
        ctx.notes.append(f"derivatives: bench_derivatives.py --help failed ({e}); built-in used")
        return None
    if "--out" not in help_text or "--sizes" not in help_text:
        ctx.notes.append("derivatives: bench_derivatives.py has neither bench_size(n, args) nor "
                         "--out/--sizes flags; built-in implementation used")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "derivatives.json"
        cmd = [sys.executable, str(path), "--out", str(out), "--sizes", *map(str, cfg["ns"])]
        for k, v in dargs.items():
            flag = "--" + k.replace("_", "-")
            if isinstance(v, bool):
                cmd += [flag] if v else []
            elif flag in help_text:
                cmd += [flag, str(v)]
        ctx.log("  " + " ".join(cmd))
        r = subprocess.run(cmd, cwd=REPO, text=True, capture_output=True)
        if r.returncode != 0 or not out.is_file():
            ctx.notes.append(f"derivatives: bench_derivatives.py failed (rc {r.returncode}): "
                             f"{r.stderr[-500:]}; built-in used")
            return None
        raw = read_json(out)
    src = "bench_derivatives.py (subprocess)"
    return dict(config=dict(cfg, source=src, command=cmd),
                records=[_bd_record(row, ctx, src) for row in raw.get("rows", [])], delegated=raw)


def run_derivatives(cfg: dict, ctx: Context) -> dict:
    """Per-state time of inverse dynamics and its derivative passes, analytic vs autodiff.

    Delegated to bench_derivatives.py when it can run (see :func:`_delegate_derivatives`); the
    built-in fallback times the same quantities the same way: jit(vmap(f)) over ``batch`` states
    (fewer for the full second-derivative tensor at large n), per state = call / batch, on the
    same models (random_chain_xml(n, seed=0), or planar chains with delegate model "planar").
    """
    out = _delegate_derivatives(cfg, ctx)
    if out is not None:
        return out
    import jax
    import jax.numpy as jnp

    d = cfg.get("delegate", {})
    family, batch0 = d.get("model", "random"), int(d.get("batch", 256))
    budget = float(d.get("second_budget", 1e9))
    records = []
    floor = time_fn(jax.jit(lambda x: x + 1.0), jnp.ones(3), repeats=cfg["repeats"])
    records.append(_rec(ctx, "derivatives", "dispatch_floor", floor, impl="jax", method="-",
                        quantity="dispatch_floor", n=0, batch=1))
    for n in cfg["ns"]:
        name = f"{family}_chain_{n}"
        if not ctx.store.available(name):
            ctx.notes.append(f"derivatives: model {name} not available; n = {n} skipped")
            continue
        model = ctx.store.get(name)
        outs = {}
        for (quantity, method), f in _deriv_fns(model).items():
            B = batch0
            if quantity == "second":  # same cap as bench_derivatives.py
                B = min(B, max(8, int(budget / (4 * n * 6 * (3 * n) ** 2 * 8))))
            s = _states(n, B, seed=100 + n)
            args = [jnp.asarray(s[k]) for k in ("q", "qd", "qdd", "lam")]
            jf = jax.jit(jax.vmap(f))
            t = time_fn(jf, *args, repeats=cfg["repeats"])
            outs[(quantity, method)] = jf(*args)[:8]
            rec = _rec(ctx, "derivatives", f"{quantity}/{method}/n{n}", t, items=B, impl="lie_opt",
                       method=method, quantity=quantity, n=n, batch=B, model=name,
                       variant={"analytic": "analytic", "autodiff": {
                           "first": "jax.jacfwd", "second": "jax.jacfwd(jax.jacfwd)",
                           "contracted": "jax.hessian(lam . tau)"}.get(quantity)}[method],
                       walk="scan" if n > 16 else "loop")
            if method == "autodiff" and (quantity, "analytic") in outs:
                rec["check_rel_err_vs_analytic"] = _rel_err(outs[(quantity, "analytic")], outs[(quantity, method)])
            records.append(rec)
            ctx.log(f"  n={n:3d} {quantity:10s} {method:8s} vmap {B:5d}: compile "
                    f"{t['compile_s']:.2f} s, {_fmt_s(t['run']['median'] / B)} per state "
                    f"(IQR {_fmt_s(t['run']['iqr'] / B)})")
    return dict(config=dict(cfg, source="built-in (benchmarks/suites.py)",
                            timing="jit(vmap) over `batch` states; per state = call / batch"),
                records=records)


# ============================================================================== peers
def run_peers(cfg: dict, ctx: Context) -> dict:
    """lie_opt against MuJoCo (C, mj_inverse / mjd_inverseFD), MJX (mjx.inverse vmapped and
    jax.hessian through it) and Pinocchio (rnea, computeRNEADerivatives) on planar chains.

    JAX functions are vmapped over ``batch`` states (per-state time = call time / batch); C
    functions are called in a Python loop over ``loop_states`` states (state copied in each call).
    Constraints are disabled in the MuJoCo model so mj_inverse is the plain RNEA (no contacts);
    every peer's output is checked against lie_opt's on the same states.
    """
    import numpy as np

    records = []
    try:
        import mujoco
    except ImportError as e:
        mujoco = None
        ctx.notes.append(f"peers: mujoco not importable ({e}): MuJoCo C and MJX peers skipped")
    mjx = None
    if mujoco is not None:
        try:
            from mujoco import mjx
        except Exception as e:
            ctx.notes.append(f"peers: mujoco.mjx not importable ({type(e).__name__}: {e}): MJX skipped")
    try:
        import pinocchio as pin
    except ImportError as e:
        pin = None
        ctx.notes.append(f"peers: pinocchio not importable ({e}): Pinocchio skipped "
                         "(pip install pin)")
    if mujoco is None and pin is None:
        return dict(config=cfg, records=[], skipped="no peer library installed")

    import jax
    import jax.numpy as jnp

    from lie_opt import derivatives as D
    from lie_opt import inverse_dynamics

    B, R = cfg["batch"], cfg["repeats"]
    for n in cfg["ns"]:
        S = cfg["loop_states"]
        name = f"planar_chain_{n}"
        try:
            xml = xml_of(name)
            model = ctx.store.get(name)
        except Exception as e:
            ctx.notes.append(f"peers: {name}: {type(e).__name__}: {e}; skipped")
            continue
        S = min(S, B)  # the C loops reuse the first S of the B states (checked against lie_opt)
        st = _states(n, B, seed=200 + n)
        Q, QD, QDD, LAM = (st[k] for k in ("q", "qd", "qdd", "lam"))
        J = [jnp.asarray(st[k]) for k in ("q", "qd", "qdd", "lam")]
        common = dict(n=n, model=name)

        # ---- lie_opt, vmapped over B states
        lie = {
            "id": jax.jit(jax.vmap(lambda q, qd, qdd, lam: inverse_dynamics(model, q, qd, qdd))),
            "first": jax.jit(jax.vmap(lambda q, qd, qdd, lam: D.first_order(model, q, qd, qdd)[1])),
            "contracted": jax.jit(jax.vmap(lambda q, qd, qdd, lam: D.inverse_dynamics_contracted_hessian(
                model, q, qd, qdd, lam))),
        }
        ref = {}
        for q_, f in lie.items():
            t = time_fn(f, *J, repeats=R)
            ref[q_] = np.asarray(f(*J))
            records.append(_rec(ctx, "peers", f"lie_opt/{q_}/n{n}", t, items=B, impl="lie_opt",
                                method="analytic", quantity=q_, batch=B, **common))
            ctx.log(f"  n={n:3d} lie_opt {q_:10s} vmap {B}: compile {t['compile_s']:.2f} s, "
                    f"{_fmt_s(t['run']['median'] / B)} per state")

        # ---- MuJoCo C and MJX
        if mujoco is not None:
            mj = mujoco.MjModel.from_xml_string(xml)
            mj.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(
                mujoco.mjtDisableBit.mjDSBL_CONTACT)
            mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER  # mjd_inverseFD refuses RK4
            d = mujoco.MjData(mj)

            def mj_id(i):
                d.qpos[:] = Q[i]
                d.qvel[:] = QD[i]
                d.qacc[:] = QDD[i]
                mujoco.mj_inverse(mj, d)

            out = np.zeros((S, n))
            for i in range(S):
                mj_id(i)
                out[i] = d.qfrc_inverse
            t = time_loop(mj_id, S, repeats=R)
            records.append(_rec(ctx, "peers", f"mujoco/id/n{n}", t, impl="mujoco", method="C",
                                quantity="id", batch=1, dtype="float64 (C)", api="mujoco.mj_inverse",
                                check_rel_err_vs_lie_opt=_rel_err(out, ref["id"][:S]), **common))
            dq, dv, da = (np.zeros((n, n)) for _ in range(3))
            Sf = min(S, cfg["fd_states"])

            def mj_fd(i):
                d.qpos[:] = Q[i]
                d.qvel[:] = QD[i]
                d.qacc[:] = QDD[i]
                mujoco.mjd_inverseFD(mj, d, 1e-6, 0, dq, dv, da, None, None, None, None)

            err = 0.0
            for i in range(min(Sf, 20)):
                mj_fd(i)
                got = np.concatenate([dq.T, dv.T, da.T], axis=1)  # MuJoCo's are transposed
                err = max(err, _rel_err(got, ref["first"][i]))
            t = time_loop(mj_fd, Sf, repeats=R)
            records.append(_rec(ctx, "peers", f"mujoco/first_fd/n{n}", t, impl="mujoco",
                                method="finite differences", quantity="first", batch=1,
                                dtype="float64 (C)", api="mujoco.mjd_inverseFD (eps 1e-6, forward)",
                                check_rel_err_vs_lie_opt=err, **common))
            ctx.log(f"  n={n:3d} mujoco mj_inverse {_fmt_s(records[-2]['run']['median'])}, "
                    f"mjd_inverseFD {_fmt_s(t['run']['median'])} per call")

            if mjx is not None and n not in cfg.get("mjx_ns", cfg["ns"]):
                ctx.notes.append(
                    f"peers: MJX not run at n = {n} (mjx_ns = {cfg.get('mjx_ns')}): MJX on the "
                    "CPU compiles for minutes from n = 7 on (see benchmarks/README.md)")
            elif mjx is not None:
                try:
                    mx = mjx.put_model(mj)
                    dx = mjx.make_data(mx)

                    def inv(q, qd, qdd):
                        return mjx.inverse(mx, dx.replace(qpos=q, qvel=qd, qacc=qdd)).qfrc_inverse

                    def hess(q, qd, qdd, lam):
                        x = jnp.concatenate([q, qd, qdd])
                        phi = lambda x: lam @ inv(x[:n], x[n:2 * n], x[2 * n:])
                        return jax.hessian(phi)(x)

                    fns = {"id": jax.jit(jax.vmap(lambda q, qd, qdd, lam: inv(q, qd, qdd))),
                           "contracted": jax.jit(jax.vmap(hess))}
                    for q_, f in fns.items():
                        t = time_fn(f, *J, repeats=R)
                        err = _rel_err(f(*J), ref[q_])
                        api = ("jax.vmap(mjx.inverse)" if q_ == "id" else
                               "jax.vmap(jax.hessian(lam . mjx.inverse(...).qfrc_inverse))")
                        records.append(_rec(ctx, "peers", f"mjx/{q_}/n{n}", t, items=B, impl="mjx",
                                            method="autodiff" if q_ != "id" else "-", quantity=q_,
                                            batch=B, api=api, check_rel_err_vs_lie_opt=err, **common))
                        ctx.log(f"  n={n:3d} mjx {q_:10s} vmap {B}: compile {t['compile_s']:.2f} s, "
                                f"{_fmt_s(t['run']['median'] / B)} per state (rel err {err:.1e})")
                except Exception as e:
                    ctx.notes.append(f"peers: MJX on {name} failed: {type(e).__name__}: {e}")

        # ---- Pinocchio
        if pin is not None:
            with tempfile.NamedTemporaryFile("w", suffix=".xml", delete=False) as fh:
                fh.write(xml)
            try:
                pm = pin.buildModelFromMJCF(fh.name)
            except Exception as e:
                ctx.notes.append(f"peers: pin.buildModelFromMJCF({name}) failed: "
                                 f"{type(e).__name__}: {e}; Pinocchio skipped there")
                pm = None
            finally:
                os.unlink(fh.name)
            if pm is not None and pm.nv != n:
                ctx.notes.append(f"peers: Pinocchio's model of {name} has nv = {pm.nv} != {n}; skipped")
                pm = None
            if pm is not None:
                pd = pm.createData()
                out = np.array([pin.rnea(pm, pd, Q[i], QD[i], QDD[i]) for i in range(S)])
                t = time_loop(lambda i: pin.rnea(pm, pd, Q[i], QD[i], QDD[i]), S, repeats=R)
                records.append(_rec(ctx, "peers", f"pinocchio/id/n{n}", t, impl="pinocchio",
                                    method="C++", quantity="id", batch=1, dtype="float64 (C++)",
                                    api="pin.rnea", check_rel_err_vs_lie_opt=_rel_err(out, ref["id"][:S]),
                                    **common))
                err = 0.0
                for i in range(20):
                    pin.computeRNEADerivatives(pm, pd, Q[i], QD[i], QDD[i])
                    M = np.triu(pd.M) + np.triu(pd.M, 1).T  # Pinocchio fills the upper triangle
                    got = np.concatenate([pd.dtau_dq, pd.dtau_dv, M], axis=1)
                    err = max(err, _rel_err(got, ref["first"][i]))
                t2 = time_loop(lambda i: pin.computeRNEADerivatives(pm, pd, Q[i], QD[i], QDD[i]),
                               S, repeats=R)
                records.append(_rec(ctx, "peers", f"pinocchio/first/n{n}", t2, impl="pinocchio",
                                    method="analytic (C++)", quantity="first", batch=1,
                                    dtype="float64 (C++)", api="pin.computeRNEADerivatives",
                                    check_rel_err_vs_lie_opt=err, **common))
                ctx.log(f"  n={n:3d} pinocchio rnea {_fmt_s(t['run']['median'])}, "
                        f"computeRNEADerivatives {_fmt_s(t2['run']['median'])} per call")
    return dict(config=dict(cfg, timing="JAX: jit(vmap) over `batch` states, per state = call / "
                            "batch; C/C++: Python loop over `loop_states` states, per call "
                            "(includes the Python call and the copy of the state)"),
                records=records)


# ============================================================================== hessian_vs_params
def _fit_slope(xs, ys):
    """Least-squares slope and intercept of log y against log x."""
    import numpy as np

    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    if len(lx) < 2:
        return None, None
    a, b = np.polyfit(lx, ly, 1)
    return float(a), float(b)


def _problem_for(name: str, store, K: int):
    import numpy as np

    import lie_opt

    if name == "two_link":
        return lie_opt.MinEffortProblem(store.get("two_link"), start=[-np.pi / 2, 0.0],
                                        goal=[np.pi / 2, 0.0], duration=1.0, num_control_points=K)
    model = store.get(name)
    rng = np.random.default_rng(7)
    start, goal = rng.uniform(-0.5, 0.5, (2, model.n))
    return lie_opt.MinEffortProblem(model, start=start, goal=goal, duration=1.0,
                                    num_control_points=K)


def run_hessian_vs_params(cfg: dict, ctx: Context) -> dict:
    """Time of the exact cost Hessian (``cost_grad_hessian``, value + gradient + Hessian) of
    MinEffortProblem against the number of spline parameters P = (K - 6) n, analytic vs autodiff,
    with the log-log slope of time against P (the paper: linear growth, slope 1)."""
    import jax
    import jax.numpy as jnp

    records, fits = [], []
    for name in cfg["models"]:
        if not ctx.store.available(name):
            ctx.notes.append(f"hessian_vs_params: model {name} not available; skipped")
            continue
        for method in ("analytic", "autodiff"):
            pts = []
            for K in cfg["control_points"]:
                prob = _problem_for(name, ctx.store, K)
                theta = prob.initial_guess()
                theta = theta + 0.05 * jnp.sin(jnp.arange(theta.shape[0], dtype=theta.dtype))
                f = jax.jit(lambda th, prob=prob: prob.cost_grad_hessian(th, method))
                t = time_fn(f, theta, repeats=cfg["repeats"])
                N = int(prob.spline.nodes.shape[0])
                records.append(_rec(ctx, "hessian_vs_params", f"{name}/{method}/K{K}", t,
                                    impl="lie_opt", method=method, model=name, n=prob.num_coordinates,
                                    K=K, P=prob.num_params, samples=N, batch=1))
                pts.append((prob.num_params, t["run"]["median"], K))
                ctx.log(f"  {name:16s} {method:8s} K={K:3d} P={prob.num_params:4d} compile "
                        f"{t['compile_s']:.2f} s, run {_fmt_s(t['run']['median'])}")
            slope, icpt = _fit_slope([p[0] for p in pts], [p[1] for p in pts])
            fits.append(dict(model=name, method=method, slope_vs_P=slope, intercept=icpt,
                             points=[dict(P=p, K=k, run_s=r) for p, r, k in pts],
                             paper="linear growth (slope 1)"))
            ctx.log(f"  {name} {method}: log-log slope of time vs P = {slope:.2f} (paper: 1)")
    return dict(config=dict(cfg, what="jit(problem.cost_grad_hessian(theta, derivatives)), "
                            "exact Hessian, one call per measurement"), records=records, fits=fits)


# ============================================================================== closed_derivatives
def run_closed_derivatives(cfg: dict, ctx: Context) -> dict:
    """Per-state cost of the closed-chain torques' first derivatives and contracted Hessian
    lam . d2tau_A/dx_a2 (lie_opt.closed), analytic against autodiff (jacfwd / hessian through the
    implicit-function custom_jvp), jit(vmap) over random feasible states of the case studies."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    records = []
    for case in cfg["cases"]:
        if not ctx.store.available(f"case_{case}"):
            ctx.notes.append(f"closed_derivatives: case {case} not available; skipped")
            continue
        dyn = _case_problem(case, ctx.store).dynamics
        na, B = dyn.num_coordinates, cfg["batch"]
        rng = np.random.default_rng(7)
        ref = np.asarray(dyn.reference)[list(dyn.independent)]
        X = jnp.asarray(np.concatenate([ref + 0.3 * rng.uniform(-1, 1, (B, na)),
                                        rng.normal(size=(B, 2 * na))], 1))
        lam = jnp.asarray(rng.normal(size=(B, dyn.num_torques)))
        split = lambda x: (x[:na], x[na : 2 * na], x[2 * na :])
        out = {}
        for quantity in ("first", "contracted"):
            for method in ("analytic", "autodiff"):
                if quantity == "first":
                    f = jax.jit(jax.vmap(lambda x, l: dyn.torques_and_jacobian(*split(x), method)[1]))
                else:
                    f = jax.jit(jax.vmap(lambda x, l: dyn.contracted_hessian(*split(x), l, method)))
                t = time_fn(f, X, lam, repeats=cfg["repeats"])
                out[quantity, method] = np.asarray(f(X, lam))
                rec = _rec(ctx, "closed_derivatives", f"{case}/{quantity}/{method}", t, items=B,
                           impl="lie_opt", case=case, quantity=quantity, method=method, batch=B,
                           n=dyn.model.n, na=na)
                records.append(rec)
                ctx.log(f"  {case:12s} {quantity:10s} {method:8s}: {_fmt_s(rec['per_item']['median'])} "
                        f"per state, compile {t['compile_s']:.1f} s")
            a, d = out[quantity, "analytic"], out[quantity, "autodiff"]
            records[-2]["check_rel_err_vs_autodiff"] = float(np.max(np.abs(a - d)) / max(np.max(np.abs(d)), 1e-300))
    return dict(config=dict(cfg, what="jit(vmap(ClosedChainDynamics.torques_and_jacobian | "
                            "contracted_hessian)) over `batch` random feasible states; per state = "
                            "call / batch"), records=records)


# ============================================================================== solves
def _case_problem(case: str, store):
    import lie_opt

    cs = store.get(f"case_{case}")
    return lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                    int(cs["num_control_points"]), **cs["closed_kwargs"])


def run_solves(cfg: dict, ctx: Context) -> dict:
    """The paper's Table I: iterations, final cost, time of a solve after compilation and the
    compile time, for steepest descent, BFGS and Newton, analytic vs autodiff derivatives."""
    import lie_opt

    records = []
    for case in cfg["cases"]:
        if not ctx.store.available(f"case_{case}"):
            ctx.notes.append(f"solves: case {case} not available; skipped")
            continue
        prob = _case_problem(case, ctx.store)
        for method in ("steepest_descent", "bfgs", "newton"):
            max_iter = SD_MAX_ITER.get(case, DEFAULT_MAX_ITER[method]) if method == "steepest_descent" \
                else DEFAULT_MAX_ITER[method]
            for derivs in ("analytic", "autodiff"):
                call = lambda: lie_opt.solve(prob, method=method, derivatives=derivs,
                                             max_iter=max_iter, throw=False)
                t = time_fn(call, repeats=cfg["repeats"], budget_s=20.0, min_repeat_s=0.0)
                r = call()
                paper = PAPER.get(case, {}).get(method)
                rec = _rec(ctx, "solves", f"{case}/{method}/{derivs}", t, impl="lie_opt",
                           method=method, derivatives=derivs, case=case, batch=1,
                           P=prob.num_params, max_iter=max_iter, iterations=int(r.iterations),
                           status=lie_opt.Status(int(r.status)).name, cost=float(r.cost),
                           grad_norm=float(r.grad_norm),
                           paper_iterations=None if paper is None else paper["iterations"],
                           paper_note=None if paper is None else paper["note"])
                records.append(rec)
                ctx.log(f"  {case:12s} {method:16s} {derivs:8s} it {int(r.iterations):4d} "
                        f"{rec['status']:15s} cost {float(r.cost):.6g} compile "
                        f"{t['compile_s']:.1f} s run {_fmt_s(t['run']['median'])}"
                        + (f"  (paper: {paper['note']})" if paper else ""))
        # Same optimum from both derivative implementations?
        for method in ("bfgs", "newton"):
            a = [r for r in records if r["case"] == case and r["method"] == method]
            if len(a) == 2:
                c = [r["cost"] for r in a]
                a[0]["cost_rel_diff_analytic_vs_autodiff"] = abs(c[0] - c[1]) / max(abs(c[0]), 1e-300)
    return dict(config=dict(cfg, timing="lie_opt.solve(...) wall time incl. dispatch; compile_s = "
                            "first call (trace + compile + solve)"), records=records)


# ============================================================================== batch
def run_batch(cfg: dict, ctx: Context) -> dict:
    """Solves per second of lie_opt.solve_batch (Newton, analytic, fixed max_iter) against the
    batch size, random start/goal pairs, on each of ``cfg["devices"]``: "default" (jax's default
    device), "cpu" or "gpu" (the first device of that platform), so that on a GPU host
    ``--set 'batch.devices=["gpu","cpu"]'`` measures both side by side in one run."""
    import contextlib

    import jax
    import numpy as np

    import lie_opt

    records = []
    gtol = cfg["gtol"][ctx.dtype]
    for where in cfg.get("devices", ["default"]):
        if where == "default":
            dev, scope = jax.devices()[0], contextlib.nullcontext()
        else:
            try:
                dev = jax.devices(where)[0]
            except RuntimeError as e:
                ctx.notes.append(f"batch: no {where} device ({e}); skipped")
                continue
            scope = jax.default_device(dev)
        with scope:
            records += _batch_on(cfg, ctx, dev, gtol, where)
    return dict(config=dict(cfg, what="lie_opt.solve_batch(problem, starts, goals, method='newton', "
                            "max_iter=max_iter, gtol=gtol[dtype]) on each of `devices`; solves/s = "
                            "B / median wall time of the call"), records=records)


def _batch_on(cfg: dict, ctx: Context, dev, gtol: float, where: str) -> list[dict]:
    import collections

    import numpy as np

    import lie_opt

    records = []
    on_cpu = dev.platform == "cpu"
    for name in cfg["models"]:
        if not ctx.store.available(name):
            ctx.notes.append(f"batch: model {name} not available; skipped")
            continue
        prob = _problem_for(name, ctx.store, 9)
        n = prob.num_coordinates
        lim = np.pi if name == "two_link" else 0.5
        sizes = cfg["sizes"]
        if on_cpu and name in cfg.get("cpu_sizes", {}):
            sizes = cfg["cpu_sizes"][name]
            ctx.notes.append(f"batch: {name} on the CPU with batch sizes {sizes} (preset cpu_sizes; "
                             f"{cfg['sizes']} on a GPU)")
        for B in sizes:
            rng = np.random.default_rng(1000 + B)
            starts, goals = rng.uniform(-lim, lim, (2, B, n))
            call = lambda: lie_opt.solve_batch(prob, starts, goals, method="newton",
                                               max_iter=cfg["max_iter"], gtol=gtol,
                                               matmul_precision=cfg["matmul_precision"])
            t = time_fn(call, repeats=cfg["repeats"], budget_s=30.0, min_repeat_s=0.0)
            res = call()
            it = np.asarray(res.iterations)
            statuses = collections.Counter(lie_opt.Status(int(s)).name for s in np.asarray(res.status))
            med = t["run"]["median"]
            records.append(_rec(ctx, "batch", f"{name}/B{B}/{dev.platform}", t, items=B,
                                impl="lie_opt", method="newton", derivatives="analytic", model=name,
                                n=n, batch=B, max_iter=cfg["max_iter"], gtol=gtol,
                                matmul_precision=cfg["matmul_precision"], solves_per_s=B / med,
                                solves_per_s_range=[B / t["run"]["max"], B / t["run"]["min"]],
                                iterations_median=float(np.median(it)), iterations_max=int(it.max()),
                                statuses=dict(statuses), devices=[str(dev)], platform=dev.platform,
                                device_requested=where,
                                # per problem (same seeds on every machine and dtype), so runs can
                                # be compared problem by problem (python -m benchmarks compare)
                                costs=[float(f"{c:.9g}") for c in np.asarray(res.cost, np.float64)],
                                status_codes=[int(s) for s in np.asarray(res.status)]))
            ctx.log(f"  {name:16s} {dev.platform:4s} B={B:5d}: compile {t['compile_s']:.1f} s, run "
                    f"{_fmt_s(med)} = {B / med:,.0f} solves/s; iterations median {np.median(it):.0f} "
                    f"max {it.max()}; {dict(statuses)}")
    return records


RUNNERS = dict(derivatives=run_derivatives, closed_derivatives=run_closed_derivatives, peers=run_peers,
               hessian_vs_params=run_hessian_vs_params, solves=run_solves, batch=run_batch)


def models_needed(suite_preset: str = "full") -> list[str]:
    """Every model name the suites of a preset use (for export-models)."""
    p = PRESETS[suite_preset]
    names = {"two_link", f"random_chain_{QUICK_CHAIN}"}
    family = p["derivatives"].get("delegate", {}).get("model", "random")
    names |= {f"{family}_chain_{n}" for n in p["derivatives"]["ns"]}
    names |= {f"planar_chain_{n}" for n in p["peers"]["ns"]}
    names |= set(p["hessian_vs_params"]["models"]) | set(p["batch"]["models"])
    names |= {f"case_{c}" for c in p["solves"]["cases"] + p["closed_derivatives"]["cases"]}
    return sorted(names)
