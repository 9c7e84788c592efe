"""``python -m benchmarks``: lie_opt's benchmarks (see benchmarks/README.md).

    python -m benchmarks run --suite quick|full --device cpu|gpu --out DIR [--dtype float64|float32]
                             [--models DIR] [--only SUITE,...] [--set SUITE.KEY=JSON ...]
    python -m benchmarks plot DIR          # PNGs + headline.md into DIR
    python -m benchmarks table DIR         # print the headline tables (markdown)
    python -m benchmarks compare DIR DIR [...] [--out FILE]   # batch runs side by side
    python -m benchmarks export-models DIR [--suite quick|full] [--also robot_panda ...]

``run`` writes DIR/<suite>.json per suite, DIR/meta.json and DIR/headline.md; it exits non-zero
if a suite raised (the others still run, and a failed suite keeps the records it made).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
import traceback
from pathlib import Path

from . import common, report


def override(preset: dict, settings: list[str]) -> dict:
    """A copy of ``preset`` with ``SUITE.KEY=JSON`` settings applied."""
    preset = copy.deepcopy(preset)
    for item in settings:
        key, _, value = item.partition("=")
        suite, _, field = key.partition(".")
        if field not in preset.get(suite, {}):
            raise SystemExit(f"--set {item!r}: expected SUITE.KEY=JSON with a preset setting; have "
                             + "; ".join(f"{s}: {', '.join(v)}" for s, v in preset.items()))
        try:
            preset[suite][field] = json.loads(value)
        except json.JSONDecodeError as e:
            raise SystemExit(f"--set {item!r}: value is not JSON ({e})") from None
    return preset


def cmd_run(args) -> int:
    common.setup_jax(args.device, args.dtype)
    from .suites import PRESETS, SUITES

    preset = override(PRESETS[args.suite], args.set)
    selected = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else list(SUITES)
    if unknown := [s for s in selected if s not in SUITES]:
        raise SystemExit(f"--only: unknown suite(s) {unknown}; have {list(SUITES)}")
    out, store = Path(args.out), common.ModelStore(args.models)
    run_info = dict(preset=args.suite, device=args.device, dtype=args.dtype, models=store.source)
    meta = dict(command=" ".join(sys.argv), suite=args.suite, overrides=args.set, **run_info,
                machine=common.machine(), suites={})
    t_all = time.perf_counter()
    for name in selected:
        print(f"== {name} ({args.suite}, {args.device}, {args.dtype}) ==", flush=True)
        machine = common.machine()
        ctx = common.Context(store=store, dtype=args.dtype, machine=machine, suite=name,
                             log=lambda m: print(m, flush=True))
        t0, error, extra = time.perf_counter(), None, {}
        try:
            extra = SUITES[name].run(dict(preset[name]), ctx)
        except Exception as e:  # noqa: BLE001 - one broken suite must not lose the others
            traceback.print_exc()
            error = f"{type(e).__name__}: {e}"
        wall = time.perf_counter() - t0
        config = dict(preset[name], what=extra.pop("what", None))
        common.write_json(out / f"{name}.json", dict(
            suite=name, **run_info, wall_s=wall, load_average_start=machine["load_average"],
            machine=machine, notes=ctx.notes, error=error, config=config, records=ctx.records, **extra))
        meta["suites"][name] = dict(wall_s=round(wall, 1), records=len(ctx.records), error=error, notes=ctx.notes)
        print("".join(f"  note: {n}\n" for n in ctx.notes)
              + f"  {name}: {wall:.0f} s, {len(ctx.records)} records -> {out / name}.json", flush=True)
    meta.update(wall_s=round(time.perf_counter() - t_all, 1), load_average_end=common.load_average())
    common.write_json(out / "meta.json", meta)
    md = report.headline(out)
    (out / "headline.md").write_text(md)
    print(md + f"total {meta['wall_s']:.0f} s; results in {out}", flush=True)
    return 1 if any(v["error"] for v in meta["suites"].values()) else 0


def cmd_export(args) -> int:
    common.setup_jax("cpu", "float64")
    from .suites import models_needed

    index = common.export_models(args.dir, models_needed(args.suite) + list(args.also))
    for k, v in index.items():
        print(f"  {k:22s} n={v['n']:3d} {v['bytes']:7d} bytes")
    print(f"exported {len(index)} models ({sum(v['bytes'] for v in index.values()) / 1024:.0f} KiB) to {args.dir}")
    return 0


def cmd_compare(args) -> int:
    md = report.compare(args.dirs)
    if args.out:
        Path(args.out).write_text(md)
    print(md)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a preset's suites")
    r.add_argument("--suite", choices=("quick", "full"), default="quick")
    r.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    r.add_argument("--out", required=True, help="results folder, e.g. benchmarks/results/cpu_quick")
    r.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    r.add_argument("--models", help="folder written by export-models (no mujoco needed)")
    r.add_argument("--only", help="comma-separated suites: derivatives,closed_derivatives,peers,"
                   "hessian_vs_params,solves,batch")
    r.add_argument("--set", action="append", default=[], metavar="SUITE.KEY=JSON",
                   help="override a preset setting, e.g. --set 'batch.models=[\"two_link\"]' (repeatable)")
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("plot", help="PNG figures and headline.md from a results folder")
    p.add_argument("dir")
    p.set_defaults(func=lambda a: print("wrote " + ", ".join(str(Path(a.dir) / f) for f in report.plot(a.dir))))
    t = sub.add_parser("table", help="print the headline tables of a results folder")
    t.add_argument("dir")
    t.set_defaults(func=lambda a: print(report.headline(a.dir)))
    c = sub.add_parser("compare", help="batch results of several runs side by side (first = reference)")
    c.add_argument("dirs", nargs="+")
    c.add_argument("--out", help="also write the markdown to this file")
    c.set_defaults(func=cmd_compare)
    e = sub.add_parser("export-models", help="pickle the suites' Models (for --models)")
    e.add_argument("dir")
    e.add_argument("--suite", choices=("quick", "full"), default="full",
                   help="export the models of this preset (full includes quick's)")
    e.add_argument("--also", nargs="+", default=[], metavar="NAME",
                   help="more models, e.g. robot_panda (a robot of lie_opt.robots, rigid)")
    e.set_defaults(func=cmd_export)
    args = ap.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
