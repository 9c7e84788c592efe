"""Where a pass's time goes: the compiled program's operations (XLA's thunks: fusions, dots,
copies) timed one by one from a profiler trace of repeated calls.

    python benchmarks/profile_pass.py PASS MODEL [--batch 1024] [--calls 10] [--top 15]
        [--device cpu|gpu] [--store benchmarks/results/models] [--reuse-host-memory]

PASS: id, first, contracted, full (as in bench_passes.py); MODEL: a name of the benchmarks' model
store. jit(vmap) over ``batch`` random states, compiled with ``lie_opt.compiler_options()``,
float64. Prints the wall time per state of one call, then the ``top`` operations by time:
microseconds per state (summed over the calls, divided by calls x batch), how many times per
call it ran, its share of the summed operation time and its result's shape in the compiled HLO.
On a CPU the operations of one call may run on several threads at once, so their sum can pass
the wall time. The trace is written under a temporary folder and its events read back (the
``*.trace.json.gz`` that ``jax.profiler.trace`` writes); the runtimes' own events are left out.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks import common  # noqa: E402
from benchmarks.bench_passes import PASSES, pass_fn  # noqa: E402

# trace events of the runtime around the operations (and Python's, "$..."), not operations
RUNTIME = ("ThunkExecutor", "SlinkyThreadPool", "ThreadpoolListener", "Pjit", "Await", "PjRt",
           "Execute", "ParseArguments", "Handle inputs", "AllocateOutputBuffers", "Wait for",
           "PythonRefManager", "cuLaunch",
           "cudaLaunch", "cuStream", "cuEvent", "cuMem", "cuCtx", "cudaMem", "cudaStream", "cudaEvent",
           "cuGraph", "command_buffer", "XLA GPU module", "UNKNOWN", "GetEvent", "Build buffer",
           "BUFFER_FLUSH")


def operation_times(trace_dir: Path) -> tuple[collections.Counter, collections.Counter]:
    """({event name: total microseconds}, {event name: count}) of the complete events of the
    trace's perfetto JSON, the runtime's own events left out."""
    path = next(trace_dir.rglob("*.trace.json.gz"))
    total: collections.Counter = collections.Counter()
    count: collections.Counter = collections.Counter()
    for e in json.load(gzip.open(path))["traceEvents"]:
        name = e.get("name", "")
        if e.get("ph") == "X" and not (name.startswith(("$", "end: ")) or any(r in name for r in RUNTIME)):
            total[name] += e["dur"]
            count[name] += 1
    return total, count


def result_shapes(hlo: str) -> dict[str, str]:
    """{instruction name: result shape} of the entry computation's instructions, each also under
    its kernel's name on a GPU (``loop_add_fusion.7`` as ``loop_add_fusion_7``)."""
    entry = hlo[hlo.index("\nENTRY"):]
    found = re.finditer(r"^\s*(?:ROOT )?%([\w.\-]+) = (\([^)]*\)|\S+?\])", entry, re.M)
    shapes = {m[1]: re.sub(r"\{[^}]*\}", "", m[2]) for m in found}  # layouts dropped
    return {**{k.replace(".", "_"): v for k, v in shapes.items()}, **shapes}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("quantity", choices=PASSES, metavar="PASS")
    ap.add_argument("model")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--calls", type=int, default=10)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--store", help="an export-models folder (no mujoco needed)")
    ap.add_argument("--reuse-host-memory", action="store_true",
                    help="lie_opt.reuse_host_memory() first (glibc's malloc keeps freed memory)")
    args = ap.parse_args(argv)
    jax = common.setup_jax(args.device, "float64", reuse_host_memory=args.reuse_host_memory)
    import jax.numpy as jnp

    import lie_opt

    model = common.ModelStore(args.store).get(args.model)
    X = tuple(jnp.asarray(x) for x in common.states(model.n, args.batch, 0))
    fn = pass_fn(args.quantity)
    compiled = jax.jit(jax.vmap(lambda *s: fn(model, *s))).lower(*X).compile(lie_opt.compiler_options())
    for _ in range(3):
        jax.block_until_ready(compiled(*X))
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp):
            t0 = time.perf_counter()
            for _ in range(args.calls):
                jax.block_until_ready(compiled(*X))
            wall = (time.perf_counter() - t0) / args.calls
        total, count = operation_times(Path(tmp))
    shapes = result_shapes(compiled.as_text())
    per_state = 1.0 / (args.calls * args.batch)  # trace durations are in microseconds
    ops = sum(total.values())
    print(f"{args.quantity} on {args.model} (n = {model.n}), batch {args.batch}, "
          f"{jax.devices()[0].device_kind}: {wall * 1e6 / args.batch:.3g} us per state per call "
          f"(traced); {len(total)} operations, {ops * per_state:.3g} us per state summed")
    for name, us in total.most_common(args.top):
        print(f"  {us * per_state:9.3g} us  {100 * us / ops:5.1f} %  x{count[name] / args.calls:<4g} "
              f"{name:32s} {shapes.get(name, '')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
