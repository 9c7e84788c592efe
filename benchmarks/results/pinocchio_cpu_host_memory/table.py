"""A README's table from run_pinocchio.sh logs: lie_opt's time over Pinocchio's C++ loop, per pass.

    python benchmarks/results/pinocchio_cpu_host_memory/table.py [--times] [--from-logs] [FOLDER RUN...]

Each RUN is a folder under FOLDER holding a ``log_pinocchio.txt`` and, where the run wrote them,
its ``derivatives_*.json`` (whose medians, at full precision, are read before the log's rounded
times; ``--from-logs``: the logs' figures alone, as the tables of the older folders were made);
without arguments, this folder's three runs. ``--times``: one row per model instead, each pass's per-state times in the
first run (lie_opt / Pinocchio) and the range of the ratio over all runs.
"""

import json
import re
import sys
from pathlib import Path

TIMES = "--times" in sys.argv[1:]
FROM_LOGS = "--from-logs" in sys.argv[1:]
ARGS = [a for a in sys.argv[1:] if a not in ("--times", "--from-logs")]
if len(ARGS) == 1:
    sys.exit("usage: table.py [--times] [FOLDER RUN...]: name the runs under FOLDER")
HERE, RUNS = (Path(ARGS[0]), ARGS[1:]) if len(ARGS) > 1 else (Path(__file__).parent, ("on_1", "off", "on_2"))
UNIT = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}
PASSES = (("id", "rnea"), ("first", "computeRNEADerivatives"),
          ("contracted", "ComputeRNEASecondOrderDerivatives"), ("second", "ComputeRNEASecondOrderDerivatives"))
NAMES = {"id": "inverse dynamics / rnea", "first": "first derivatives / computeRNEADerivatives",
         "contracted": "contracted Hessian / full tensor", "second": "full tensor / full tensor"}


def us(value: str, unit: str) -> float:
    return float(value) * UNIT[unit]


def medians(folder: Path) -> tuple[dict, dict]:
    """{(n, pass): lie_opt us} and {(n, peer): Pinocchio us} from a run's JSON records."""
    ours, peer = {}, {}
    for path in sorted(folder.glob("derivatives_*.json")):
        for r in json.loads(path.read_text())["records"]:
            head, *rest = r["name"].split("/")
            if rest[:2] == ["analytic", "auto"]:
                ours[r["n"], head] = 1e6 * r["per_item"]["median"]
            elif head == "pinocchio_cpp":
                peer[r["n"], r["api"].split("::")[-1]] = 1e6 * r["per_item"]["median"]
    return ours, peer


def read(folder: Path) -> tuple[dict, dict]:
    """The run's times: the JSONs' medians, the log's figures where no JSON has them."""
    ours, peer = parse((folder / "log_pinocchio.txt").read_text())
    if FROM_LOGS:
        return ours, peer
    exact_ours, exact_peer = medians(folder)
    return {**ours, **exact_ours}, {**peer, **exact_peer}


def parse(log: str) -> dict:
    """{(n, pass): lie_opt us} and {(n, peer): Pinocchio us} from a run_pinocchio.sh log."""
    ours, peer = {}, {}
    for m in re.finditer(r"n=\s*(\d+) (\w+)\s+analytic\s+auto vmap\s+\d+: compile [\d.]+ s, ([\d.e+]+) (\w+) per state", log):
        ours[int(m[1]), m[2]] = us(m[3], m[4])
    for m in re.finditer(r"n=\s*(\d+) pinocchio C\+\+ loop (\w+): ([\d.e+]+) (\w+) per state", log):
        peer[int(m[1]), m[2]] = us(m[3], m[4])
    return ours, peer


def per_state(t: float) -> str:
    return f"{t / 1e3:.3g} ms" if t >= 1e3 else f"{t:.3g} us"


def times_table(logs: dict, ns: list) -> None:
    """Per model: each pass's times in the first run and the ratio's range over the runs."""
    first = logs[RUNS[0]]
    print("| n | " + " | ".join(f"{NAMES[p]}: times | ratio" for p, _ in PASSES) + " |")
    print("|---:|" + "---:|---:|" * len(PASSES))
    for n in ns:
        cells = []
        for p, q in PASSES:
            ratios = [ours[n, p] / peer[n, q] for ours, peer in logs.values() if (n, p) in ours and (n, q) in peer]
            if not ratios:
                cells += ["-", "-"]
                continue
            lo, hi = min(ratios), max(ratios)
            if (n, p) not in first[0] or (n, q) not in first[1]:
                cells += ["-", f"{lo:.2f}-{hi:.2f}x"]
                continue
            cells += [f"{per_state(first[0][n, p])} / {per_state(first[1][n, q])}",
                      f"{lo:.2f}x" if len(ratios) == 1 else f"{lo:.2f}-{hi:.2f}x"]
        print(f"| {'Panda (9)' if n == 9 else n} | " + " | ".join(cells) + " |")


logs = {r: read(HERE / r) for r in RUNS}
ns = sorted({n for ours, _ in logs.values() for n, _ in ours})
if TIMES:
    times_table(logs, ns)
    sys.exit()
print("| pass / Pinocchio's | n | " + " | ".join(f"{r}" for r in RUNS) + " |")
print("|---|---:|" + "---:|" * len(RUNS))
for p, q in PASSES:
    for n in ns:
        cells = []
        for r in RUNS:
            ours, peer = logs[r]
            cells.append(f"{ours[n, p] / peer[n, q]:.2f}x" if (n, p) in ours and (n, q) in peer else "-")
        print(f"| {NAMES[p]} | {'Panda (9)' if n == 9 else n} | " + " | ".join(cells) + " |")
