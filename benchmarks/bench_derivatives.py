"""The derivatives suite on its own, into one JSON file (the shape of a run's derivatives.json):

    python benchmarks/bench_derivatives.py [--quick] [--ns 2 7 14 28] [--batch B] [--repeats R]
        [--model random|planar] [--max-loop-autodiff N] [--max-autodiff-tensor N] [--no-pinocchio]
        [--chunk K] [--robots panda ...] [--compiler-options xla|lie_opt] [--analytic-walk auto|loop|scan]
        [--reuse-host-memory] [--out benchmarks/results/derivatives_cpu.json]

``--chunk K``: the analytic passes also mapped over chunks of K states; ``--robots``: robots of
``lie_opt.robots`` after the chains (rigid; Pinocchio's model from the same URDF);
``--compiler-options lie_opt``: every JAX row (analytic, autodiff, chunked) compiled with
``lie_opt.compiler_options()`` (the options of lie_opt's own solves) instead of XLA's defaults; ``--analytic-walk loop``: the
analytic rows with their tree walks unrolled at every size (the default unrolls up to 16 links);
``--reuse-host-memory``: ``lie_opt.reuse_host_memory()`` before anything runs (recorded in the
JSON's config).

Settings start from the full preset's derivatives block (--quick: the quick preset's); CPU,
float64. The same as ``python -m benchmarks run --only derivatives --set derivatives.KEY=...``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # also when run as a script

from benchmarks import common, report  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="start from the quick preset")
    ap.add_argument("--ns", "--sizes", type=int, nargs="+", help="chain sizes n")
    for key, typ in (("batch", int), ("repeats", int), ("model", str), ("second_budget", float),
                     ("max_loop_autodiff", int), ("max_autodiff_tensor", int), ("chunk", int)):
        ap.add_argument("--" + key.replace("_", "-"), dest=key, type=typ)
    ap.add_argument("--robots", nargs="+", help="robots of lie_opt.robots measured after the chains")
    ap.add_argument("--compiler-options", dest="compiler_options", choices=("xla", "lie_opt"),
                    help="lie_opt's passes compiled with XLA's defaults or lie_opt.compiler_options()")
    ap.add_argument("--analytic-walk", dest="analytic_walk", choices=("auto", "loop", "scan"),
                    help="the tree walk of the analytic rows (default: each model's own, 'auto')")
    ap.add_argument("--no-pinocchio", dest="pinocchio", action="store_false", default=None)
    ap.add_argument("--reuse-host-memory", dest="reuse_host_memory", action="store_true",
                    help="lie_opt.reuse_host_memory() first (glibc's malloc keeps freed memory)")
    ap.add_argument("--out", type=Path, default=common.REPO / "benchmarks/results/derivatives_cpu.json")
    args = vars(ap.parse_args(argv))
    reuse = args.pop("reuse_host_memory")
    common.setup_jax("cpu", "float64", reuse_host_memory=reuse)
    from benchmarks.suites import PRESETS, derivatives

    out, preset = args.pop("out"), "quick" if args.pop("quick") else "full"
    cfg = dict(PRESETS[preset]["derivatives"], **{k: v for k, v in args.items() if v is not None})
    ctx = common.Context(store=common.ModelStore(), dtype="float64", machine=common.machine(), suite="derivatives",
                         log=lambda m: print(m, flush=True))
    what = derivatives.run(dict(cfg), ctx)["what"]
    res = dict(suite="derivatives", preset=preset, device="cpu", dtype="float64", models="mjcf", machine=ctx.machine,
               notes=ctx.notes, config=dict(cfg, what=what, reuse_host_memory=reuse), records=ctx.records)
    common.write_json(out, res)
    print("\n".join(report.derivatives_table(res)) + f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
