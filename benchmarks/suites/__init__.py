"""The suites and the two presets.

Every suite module has ``run(cfg, ctx) -> dict``: it times what its preset block ``cfg`` names,
adds one record per figure with ``ctx.record`` (and notes with ``ctx.note``), and returns the
suite's extra JSON fields (``what``: how it measures; ``fits`` for hessian_vs_params). Its
``models(cfg)`` names the models it loads, for ``export-models``. Import this package only after
:func:`benchmarks.common.setup_jax`.
"""

from __future__ import annotations

from . import batch, closed_derivatives, derivatives, hessian_vs_params, peers, solves

SUITES = dict(derivatives=derivatives, closed_derivatives=closed_derivatives, peers=peers,
              hessian_vs_params=hessian_vs_params, solves=solves, batch=batch)

CHAIN = "random_chain_7"  # the 7-joint random chain of hessian_vs_params and batch
# Relative gradient tolerance of the batch solves: float32 cannot reach 1e-8 (eps 1.2e-7, and the
# cost sums ~100 squared torques), so it stops at 1e-4.
GTOL = dict(float64=1e-8, float32=1e-4)

PRESETS = dict(
    # quick: under 10 minutes on a 2-core CPU. Unrolled autodiff only at n = 2 and the autodiff
    # tensors up to n = 7 (at n = 14 they cost ~3 min: 47-108 ms per state, 26-33 s compiles);
    # MJX only at n = 2; the 7-joint chain's batch solves to B = 64 on a CPU (17 s a call at 256).
    quick=dict(
        derivatives=dict(ns=[2, 7, 14], model="random", batch=256, repeats=3, second_budget=1e9,
                         max_loop_autodiff=2, max_autodiff_tensor=7, pinocchio=True, compiler_options="xla"),
        closed_derivatives=dict(cases=["closed_chain", "rower"], batch=256, repeats=5),
        peers=dict(ns=[2, 7, 14], mjx_ns=[2], batch=1024, loop_states=500, fd_states=200, repeats=5),
        hessian_vs_params=dict(models=["two_link", CHAIN], control_points=[8, 16, 40], repeats=5),
        solves=dict(cases=["two_link"], repeats=5),
        batch=dict(models=["two_link", CHAIN], sizes=[1, 64, 1024], cpu_sizes={CHAIN: [1, 16, 64]},
                   max_iter=20, repeats=3, gtol=GTOL, matmul_precision="float32", devices=["default"],
                   slots=[None], cpu_slots=None),
    ),
    # full: cpu_sizes is what a CPU runs, e.g. the CPU side of batch.devices=["gpu","cpu"]
    # (throughput there is flat beyond B = 16; the 7-joint chain at 4096 would take ~5 min a call).
    full=dict(
        derivatives=dict(ns=[2, 4, 7, 14, 28, 64], model="random", batch=1024, repeats=7,
                         second_budget=1e9, max_loop_autodiff=14, max_autodiff_tensor=28, pinocchio=True,
                         compiler_options="xla"),
        closed_derivatives=dict(cases=["closed_chain", "rower"], batch=1024, repeats=7),
        peers=dict(ns=[2, 7, 14, 28], mjx_ns=[2, 7], batch=1024, loop_states=2000, fd_states=500, repeats=7),
        hessian_vs_params=dict(models=["two_link", CHAIN], control_points=list(range(8, 41, 4)), repeats=7),
        solves=dict(cases=["two_link", "closed_chain", "rower"], repeats=5),
        batch=dict(models=["two_link", CHAIN], sizes=[1, 16, 256, 1024, 4096],
                   cpu_sizes={"two_link": [1, 16, 256, 1024], CHAIN: [1, 16, 256]},
                   max_iter=20, repeats=3, gtol=GTOL, matmul_precision="float32", devices=["default"],
                   slots=[None], cpu_slots=None),
    ),
)


def models_needed(preset: str = "full") -> list[str]:
    """Every model the suites of ``preset`` load (for export-models)."""
    return sorted({m for name, mod in SUITES.items() for m in mod.models(PRESETS[preset][name])})
