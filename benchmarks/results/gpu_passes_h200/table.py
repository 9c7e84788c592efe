"""Print a results folder's tables from its JSON files:

    python benchmarks/results/gpu_passes_h200/table.py [FOLDER CARD]

(default: this folder, CARD h200; CARD h100 for one NVIDIA H100 SXM). One table per dtype of the jit(vmap) passes (vmap_*.json) with each pass's states per second, XLA's
FLOP and byte counts per state and what they come to against the H200's limits, the rate at which
reading the inputs and writing the outputs alone would fill the memory bandwidth; then the fused
Pallas kernels (the other JSONs) against the vmap timed beside them.
"""

import json
import sys
from pathlib import Path

HERE = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent
CARD = sys.argv[2] if len(sys.argv) > 2 else "h200"
# HBM bandwidth (B/s) and FLOP/s without tensor cores, from the vendors' datasheets
BANDWIDTH = {"h200": 4.8e12, "h100": 3.35e12}[CARD]
PEAK = {"float64": 34e12, "float32": 67e12}
NAMES = {"random_chain_2": "n = 2", "random_chain_7": "n = 7", "random_chain_14": "n = 14",
         "robot_panda": "Panda (n = 9)", "random_chain_28": "n = 28", "random_chain_64": "n = 64"}
PASSES = ("id", "first", "contracted", "full")
# numbers in and out per state: q, qd, qdd (and lam); tau (n), dtau/dx (n, 3n), H (3n, 3n),
# d2tau/dx2 (n, 3n, 3n)
IN_OUT = {"id": lambda n: 4 * n, "first": lambda n: 3 * n + 3 * n * n,
          "contracted": lambda n: 4 * n + 9 * n * n, "full": lambda n: 3 * n + 9 * n ** 3}


def rows(pattern: str) -> list[dict]:
    return [r for p in sorted(HERE.glob(pattern)) for r in json.loads(p.read_text())["rows"]
            if "states_per_s" in r]


def vmap_table(dtype: str) -> None:
    size = 8 if dtype == "float64" else 4
    got = {(r["model"], r["quantity"]): r for r in rows(f"vmap_{dtype}_B*.json")}
    print(f"\n{dtype}, jit(vmap):\n")
    print("| model | pass | B | states/s | XLA FLOP/state | XLA bytes/state | GB/s (% of 4.8 TB/s) "
          "| % of FLOP peak | in + out B/state | % of in + out rate | compile |".replace("4.8", f"{BANDWIDTH / 1e12:.3g}"))
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for quantity in PASSES:
        for model, label in NAMES.items():
            if (r := got.get((model, quantity))) is None:
                continue
            rate = r["states_per_s"]
            gbs, flop, io = r["bytes_per_state"] * rate, r["flops_per_state"] * rate, size * IN_OUT[quantity](r["n"])
            print(f"| {label} | {quantity} | {r['batch']} | {rate:.3g} | {r['flops_per_state']:.3g} | "
                  f"{r['bytes_per_state']:.3g} | {gbs / 1e9:.0f} ({100 * gbs / BANDWIDTH:.0f} %) | "
                  f"{100 * flop / PEAK[dtype]:.1f} % | {io} | {100 * io * rate / BANDWIDTH:.2g} % | "
                  f"{r['compile_s']:.1f} s |")


def fused_table() -> None:
    if not rows("[icf][dio]*_b*.json"):
        return
    print("\nfused_vmap (Pallas) beside jit(vmap), batch 65,536, medians:\n")
    print("| model | pass | dtype | lane ops | vmap | fused | x | fused states/s | compile vmap / fused |")
    print("|---|---|---|---:|---:|---:|---:|---:|---|")
    for r in sorted(rows("[icf][dio]*_b*.json"), key=lambda r: (PASSES.index(r["quantity"]), r["dtype"] != "float64")):
        vm, fu = r["vmap_median_s"] / r["batch"], r["fused_median_s"] / r["batch"]
        print(f"| {NAMES[r['model']]} | {r['quantity']} | {r['dtype']} | {r['lane_ops']:,} | {1e9 * vm:.3g} ns | "
              f"{1e9 * fu:.3g} ns | {vm / fu:.2f} | {r['fused_states_per_s']:.2g} | "
              f"{r['compile_s']:.1f} s / {r['fused_compile_s']:.1f} s |")


for dtype in ("float64", "float32"):
    vmap_table(dtype)
fused_table()
