"""Print this folder's tables from its JSON files: python benchmarks/results/gpu_world_h200/table.py"""

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
BANDWIDTH = 4.8e12  # B/s, H200 HBM3e (vendor's datasheet)
PEAK = {"float64": 34e12, "float32": 67e12}  # FLOP/s without tensor cores (vendor's datasheet)
NAMES = {"random_chain_2": "n = 2", "random_chain_7": "n = 7", "random_chain_14": "n = 14",
         "robot_panda": "Panda (n = 9)", "random_chain_28": "n = 28", "random_chain_64": "n = 64"}


def io_bytes(quantity: str, n: int, dtype: str) -> int:
    """Bytes a pass must read and write per state: q, qd, qdd (and lam) in; tau (n), dtau/dx
    (n, 3n), H (3n, 3n) or d2tau/dx2 (n, 3n, 3n) out."""
    size = 8 if dtype == "float64" else 4
    inputs = {"id": 3 * n, "first": 3 * n, "contracted": 4 * n, "full": 3 * n}[quantity]
    outputs = {"id": n, "first": 3 * n * n, "contracted": 9 * n * n, "full": 9 * n ** 3}[quantity]
    return size * (inputs + outputs)


def rows(tree: str, dtype: str) -> dict:
    out = {}
    for p in sorted(HERE.glob(f"{tree}_{dtype}_B*.json")):
        for r in json.loads(p.read_text())["rows"]:
            if "states_per_s" in r:
                out[r["model"], r["quantity"]] = r
    return out


for dtype in ("float64", "float32"):
    new, old = rows("new", dtype), rows("old", dtype)
    print(f"\n{dtype}:\n")
    print("| model | pass | B | states/s | 7391b5b | ratio | XLA FLOP/state | XLA bytes/state "
          "| GB/s (% of 4.8 TB/s) | % of FLOP peak | in + out B/state | % of in + out rate "
          "| compile (7391b5b) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for quantity in ("id", "first", "contracted", "full"):
        for model, label in NAMES.items():
            r = new.get((model, quantity))
            if r is None:
                continue
            o = old.get((model, quantity))
            gbs = r["bytes_per_state"] * r["states_per_s"]
            flop = r["flops_per_state"] * r["states_per_s"]
            star = " *" if r["n"] >= 28 and quantity == "id" else ""
            print(f"| {label}{star} | {quantity} | {r['batch']} | {r['states_per_s']:.3g} | "
                  f"{o['states_per_s']:.3g} | {r['states_per_s'] / o['states_per_s']:.2f}x | " if o else
                  f"| {label}{star} | {quantity} | {r['batch']} | {r['states_per_s']:.3g} | - | - | ", end="")
            io = io_bytes(quantity, r["n"], dtype)
            print(f"{r['flops_per_state']:.3g} | {r['bytes_per_state']:.3g} | {gbs / 1e9:.0f} "
                  f"({100 * gbs / BANDWIDTH:.0f} %) | {100 * flop / PEAK[dtype]:.1f} % | {io} | "
                  f"{100 * io * r['states_per_s'] / BANDWIDTH:.2g} % | {r['compile_s']:.1f} s"
                  + (f" ({o['compile_s']:.1f} s) |" if o else " |"))
