"""A README's table from run_pinocchio.sh logs: lie_opt's time over Pinocchio's C++ loop, per pass.

    python benchmarks/results/pinocchio_cpu_host_memory/table.py [FOLDER RUN...]

Each RUN is a folder under FOLDER holding a ``log_pinocchio.txt``; without arguments, this
folder's three runs.
"""

import re
import sys
from pathlib import Path

if len(sys.argv) == 2:
    sys.exit("usage: table.py [FOLDER RUN...]: name the runs under FOLDER")
HERE, RUNS = (Path(sys.argv[1]), sys.argv[2:]) if len(sys.argv) > 2 else (Path(__file__).parent, ("on_1", "off", "on_2"))
UNIT = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}
PASSES = (("id", "rnea"), ("first", "computeRNEADerivatives"),
          ("contracted", "ComputeRNEASecondOrderDerivatives"), ("second", "ComputeRNEASecondOrderDerivatives"))
NAMES = {"id": "inverse dynamics / rnea", "first": "first derivatives / computeRNEADerivatives",
         "contracted": "contracted Hessian / full tensor", "second": "full tensor / full tensor"}


def us(value: str, unit: str) -> float:
    return float(value) * UNIT[unit]


def parse(log: str) -> dict:
    """{(n, pass): lie_opt us} and {(n, peer): Pinocchio us} from a run_pinocchio.sh log."""
    ours, peer = {}, {}
    for m in re.finditer(r"n=\s*(\d+) (\w+)\s+analytic\s+auto vmap\s+\d+: compile [\d.]+ s, ([\d.e+]+) (\w+) per state", log):
        ours[int(m[1]), m[2]] = us(m[3], m[4])
    for m in re.finditer(r"n=\s*(\d+) pinocchio C\+\+ loop (\w+): ([\d.e+]+) (\w+) per state", log):
        peer[int(m[1]), m[2]] = us(m[3], m[4])
    return ours, peer


logs = {r: parse((HERE / r / "log_pinocchio.txt").read_text()) for r in RUNS}
ns = sorted({n for ours, _ in logs.values() for n, _ in ours})
print("| pass / Pinocchio's | n | " + " | ".join(f"{r}" for r in RUNS) + " |")
print("|---|---:|" + "---:|" * len(RUNS))
for p, q in PASSES:
    for n in ns:
        cells = []
        for r in RUNS:
            ours, peer = logs[r]
            cells.append(f"{ours[n, p] / peer[n, q]:.2f}x" if (n, p) in ours and (n, q) in peer else "-")
        print(f"| {NAMES[p]} | {'Panda (9)' if n == 9 else n} | " + " | ".join(cells) + " |")
