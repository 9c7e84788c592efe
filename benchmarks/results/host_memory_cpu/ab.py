"""The derivative passes with and without lie_opt.reuse_host_memory(), in fresh processes that
alternate (off, on, off, on, ...), jit(vmap) over a batch of states, lie_opt's compiler options.

    python benchmarks/results/host_memory_cpu/ab.py ROUNDS BATCH MODEL...

Each process times every pass of every model (median of alternating calls) and counts the minor
page faults per call; the table gives, per pass, the median over rounds of each setting, the
range of off / on over the rounds, and the faults per call. Models: names of the benchmarks'
model store (LIE_OPT_MODEL_STORE, else built from MJCF).
"""

import json
import os
import resource
import subprocess
import sys

import numpy as np

PASSES = ("id", "first", "contracted", "full")
FULL_MAX_LINKS = 14  # the full tensor of 1024 states of 28 links is 2 GB


def child(setting: str, batch: int, names: list[str]) -> None:
    import jax
    import jax.numpy as jnp

    import lie_opt

    applied = lie_opt.reuse_host_memory() if setting == "on" else False
    jax.config.update("jax_enable_x64", True)
    from benchmarks.common import ModelStore, time_alternating

    store = ModelStore(os.environ.get("LIE_OPT_MODEL_STORE"))
    for name in names:
        model = store.get(name)
        rng = np.random.default_rng(0)
        args = tuple(jnp.asarray(rng.uniform(-1, 1, (batch, model.n))) for _ in range(4))
        calls = {
            "id": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics(model, q, qd, qdd),
            "first": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_derivatives(model, q, qd, qdd),
            "contracted": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_contracted_hessian(
                model, q, qd, qdd, lam),
            "full": lambda q, qd, qdd, lam: lie_opt.inverse_dynamics_second_derivatives(
                model, q, qd, qdd),
        }
        if model.n > FULL_MAX_LINKS:
            del calls["full"]
        fns = {k: jax.jit(jax.vmap(f), compiler_options=lie_opt.compiler_options())
               for k, f in calls.items()}
        for f in fns.values():
            jax.block_until_ready(f(*args))
        faults = {}
        for k, f in fns.items():
            before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            for _ in range(5):
                jax.block_until_ready(f(*args))
            faults[k] = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5
        times = time_alternating(fns, args, 15)
        for k in fns:
            print(json.dumps(dict(setting=setting, applied=applied, model=name, n=model.n, pass_=k,
                                  us=float(np.median(times[k])) / batch * 1e6, faults=faults[k])),
                  flush=True)


def main(rounds: int, batch: int, names: list[str]) -> None:
    rows = []
    for r in range(rounds):
        for setting in ("off", "on"):
            out = subprocess.run([sys.executable, __file__, "--child", setting, str(batch), *names],
                                 capture_output=True, text=True, check=True).stdout
            rows += [dict(json.loads(line), round=r) for line in out.splitlines() if line.startswith("{")]
            print(f"round {r + 1} {setting}: {os.getloadavg()[0]:.2f} load", flush=True)
    from lie_opt import machine_info

    print(f"\n{machine_info()['cpu']}, {os.cpu_count()} cores, batch {batch}, {rounds} rounds "
          f"(fresh processes, off and on alternating), us per state")
    print("| model | pass | off | on | off / on (range over rounds) | page faults per call, off / on |")
    print("|---|---|---:|---:|---:|---:|")
    for name in names:
        for p in PASSES:
            got = {s: [x for x in rows if x["model"] == name and x["pass_"] == p and x["setting"] == s]
                   for s in ("off", "on")}
            if not got["off"]:
                continue
            off, on = (np.array([x["us"] for x in got[s]]) for s in ("off", "on"))
            ratio = off / on
            n = got["off"][0]["n"]
            print(f"| {name} (n = {n}) | {p} | {np.median(off):.3g} | {np.median(on):.3g} | "
                  f"{np.median(ratio):.2f}x ({ratio.min():.2f}-{ratio.max():.2f}) | "
                  f"{np.median([x['faults'] for x in got['off']]):.0f} / "
                  f"{np.median([x['faults'] for x in got['on']]):.0f} |")
    assert all(x["applied"] for x in rows if x["setting"] == "on"), "reuse_host_memory() not applied"


if __name__ == "__main__":
    if sys.argv[1] == "--child":
        child(sys.argv[2], int(sys.argv[3]), sys.argv[4:])
    else:
        main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:])
