"""What the suites share: JAX set-up, timing, the context that collects records, machine info,
JSON files, and the model store (MJCF, or the Models pickled by ``export-models``).

Importing this module imports neither jax nor mujoco: :func:`setup_jax` runs first.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

REPO = Path(__file__).resolve().parent.parent
CHAIN_SEED = 0  # random_chain_N is random_chain_xml(N, seed=CHAIN_SEED)


def setup_jax(device: str, dtype: str, reuse_host_memory: bool = False):
    """Pick the backend and float width before anything is traced (and, with
    ``reuse_host_memory``, apply ``lie_opt.reuse_host_memory()`` before JAX starts its threads);
    fail if the device is absent or the setting cannot be applied."""
    if device == "cpu" and "jax" not in sys.modules:
        os.environ["JAX_PLATFORMS"] = "cpu"  # must precede the first import of jax
    import jax

    if reuse_host_memory:
        import lie_opt

        if not lie_opt.reuse_host_memory():
            raise SystemExit("--reuse-host-memory: not applied (the C library is not glibc)")
    jax.config.update("jax_enable_x64", dtype == "float64")
    backend = jax.default_backend()
    if (backend in ("gpu", "cuda", "rocm")) if device == "gpu" else backend == "cpu":
        return jax
    raise SystemExit(f"--device {device}: jax's default backend is {backend!r} ({jax.devices()})")


# ------------------------------------------------------------------------------ machine
def load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _git(*args: str) -> str | None:  # read-only queries
    try:
        r = subprocess.run(["git", "--no-optional-locks", *args], cwd=REPO, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def machine() -> dict:
    """``lie_opt.machine_info()`` plus backend, device kind, x64, load average, git commit, time."""
    import jax

    import lie_opt

    dev, dirty = jax.devices()[0], _git("status", "--porcelain", "--untracked-files=no")
    return dict(lie_opt.machine_info(), backend=jax.default_backend(),
                device_kind=getattr(dev, "device_kind", dev.platform), device_count=jax.device_count(),
                x64=bool(jax.config.jax_enable_x64), load_average=load_average(),
                git_commit=_git("rev-parse", "HEAD"), git_dirty=None if dirty is None else bool(dirty), time_utc=utc())


# ------------------------------------------------------------------------------ timing
def _stats(samples: list[float]) -> dict:
    s = sorted(samples)
    q1, _, q3 = statistics.quantiles(s, n=4, method="inclusive") if len(s) >= 4 else (s[0], 0, s[-1])
    return dict(median=statistics.median(s), min=s[0], max=s[-1], q1=q1, q3=q3, iqr=q3 - q1, samples=s)


def memory_of(fn, *args) -> dict | None:
    """XLA's buffer assignment of jit function ``fn`` at ``args``: bytes of arguments, outputs,
    temporaries and code; peak_bytes = arguments + outputs + temporaries. None if not reported."""
    try:
        m = fn.lower(*args).compile().memory_analysis()  # the executable the calls used (cached)
    except Exception:  # noqa: BLE001 - not a jit function, or no memory analysis on this backend
        return None
    if m is None:
        return None
    out = {k: int(getattr(m, f"{k}_size_in_bytes", 0) or 0) for k in ("argument", "output", "temp", "generated_code")}
    return dict(out, peak_bytes=out["argument"] + out["output"] + out["temp"])


def time_fn(fn: Callable, *args, repeats: int = 7, min_repeat_s: float = 0.02, max_number: int = 2000,
            budget_s: float = 8.0) -> dict:
    """Time ``fn(*args)``, every call blocked until ready (latency, not pipelined throughput).

    compile_s = the first call (trace + compile + one run). Then ``repeats`` repeats (fewer, but
    at least 3, where they would pass ``budget_s``) of ``number`` calls each, ``number`` chosen so
    that a repeat lasts >= ``min_repeat_s``. run = seconds per call: median, min, max, q1, q3, iqr
    and the samples. memory = :func:`memory_of`.
    """
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    one = time.perf_counter() - t0
    number = int(min(max_number, max(1, math.ceil(min_repeat_s / max(one, 1e-9)))))
    k = int(max(3, min(repeats, budget_s // max(one * number, 1e-9))))
    samples = [one] if number == 1 else []  # a slow call's calibration run is a sample
    while len(samples) < k:
        t0 = time.perf_counter()
        for _ in range(number):
            jax.block_until_ready(fn(*args))
        samples.append((time.perf_counter() - t0) / number)
    return dict(compile_s=compile_s, run=_stats(samples), repeats=k, number=number, memory=memory_of(fn, *args))


def time_alternating(fns: dict, args: tuple, rounds: int) -> dict:
    """Seconds per call of each compiled function in ``fns`` on ``args``, the calls alternating
    (one of each per round, so that a shared host's load falls on all alike): {key: [rounds]}."""
    import jax

    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*args))
            times[k].append(time.perf_counter() - t0)
    return times


def time_loop(call: Callable[[int], Any], count: int, repeats: int = 7) -> dict:
    """Time ``for i in range(count): call(i)`` (C/C++ peers) after a warm-up loop: per call =
    loop time / count, spread over ``repeats`` loops."""
    samples = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        for i in range(count):
            call(i)
        samples.append((time.perf_counter() - t0) / count)
    return loop_timing(samples[1:], count)


def loop_timing(samples: list[float], count: int) -> dict:
    """The timing record of a C/C++ peer from its seconds per call, one sample per loop of
    ``count`` calls (as :func:`time_loop` returns it)."""
    return dict(compile_s=None, run=_stats(samples), repeats=len(samples), number=count, memory=None)


@dataclasses.dataclass
class Context:
    """What a suite's ``run(cfg, ctx)`` gets: the model store, dtype and machine block, a log, and
    the records and notes it collects."""

    store: "ModelStore"
    dtype: str
    machine: dict
    suite: str
    log: Callable[[str], None] = print
    records: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)

    def note(self, text: str) -> None:
        if f"{self.suite}: {text}" not in self.notes:
            self.notes.append(f"{self.suite}: {text}")

    def record(self, name: str, timing: dict, items: int = 1, **fields) -> dict:
        """Append one timed figure: ``fields``, compile_s, run (seconds per call), per_item (run /
        items, e.g. per state), items_per_call, repeats, number, memory and env (provenance)."""
        run, m = timing["run"], self.machine
        r = dict(suite=self.suite, name=name, **fields, compile_s=timing["compile_s"], run=run,
                 per_item={k: [x / items for x in v] if k == "samples" else v / items for k, v in run.items()},
                 items_per_call=items, repeats=timing["repeats"], number=timing["number"], memory=timing["memory"],
                 env=dict(machine=m["cpu"], device_kind=m["device_kind"], backend=m["backend"], jax=m["jax"],
                          dtype=fields.get("dtype", self.dtype), load1=(load_average() or [None])[0]))
        self.records.append(r)
        return r


def chunked(fn: Callable, K: int, compiler_options: dict | None = None) -> Callable:
    """``jax.jit`` of ``fn`` (one state) mapped over chunks of K states of its batched arguments
    (``jax.lax.map(..., batch_size=K)``), compiled with ``compiler_options``."""
    import jax

    return jax.jit(lambda *a: jax.lax.map(lambda x: fn(*x), a, batch_size=K), compiler_options=compiler_options)


def states(n: int, count: int, seed: int) -> tuple[np.ndarray, ...]:
    """(q, qd, qdd, lam), each (count, n), uniform in [-1, 1]."""
    rng = np.random.default_rng(seed)
    return tuple(rng.uniform(-1.0, 1.0, (count, n)) for _ in range(4))


def rel_err(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.max(np.abs(a - b)) / max(1e-300, float(np.max(np.abs(b)))))


def fmt_s(s: float | None) -> str:
    if s is None:
        return "-"
    unit, f = next((u, f) for u, f in (("s", 1), ("ms", 1e3), ("us", 1e6)) if s * f >= 1 or u == "us")
    return f"{s * f:.3g} {unit}"


# ------------------------------------------------------------------------------ JSON
def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic) or hasattr(x, "__array__") and hasattr(x, "shape"):
        return _plain(np.asarray(x).tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def write_json(path, obj) -> Path:
    """Indented JSON (numpy and jax values converted), written atomically."""
    path, tmp = Path(path), Path(f"{path}.tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(json.dumps(_plain(obj), indent=1) + "\n")
    os.replace(tmp, path)
    return path


def read_json(path):
    return json.loads(Path(path).read_text())


# ------------------------------------------------------------------------------ models
def xml_of(name: str) -> str:
    """The MJCF of two_link, planar_chain_N or random_chain_N."""
    from lie_opt.models import generators, path

    family, _, n = name.rpartition("_")
    if name == "two_link":
        return path("two_link").read_text()
    if family == "planar_chain":
        return generators.planar_chain_xml(int(n))
    if family == "random_chain":
        return generators.random_chain_xml(int(n), seed=CHAIN_SEED)
    raise KeyError(f"no MJCF for model {name!r}")


def rigid_robot(name: str) -> "lie_opt.Model":
    """Robot ``name`` of ``lie_opt.robots``, rigid: joint damping, armature and stiffness zeroed
    (terms Pinocchio's rnea does not model)."""
    import lie_opt

    model = lie_opt.robots.load(name)
    zero = lambda a: 0 * a
    return model.replace(damping=zero(model.damping), armature=zero(model.armature),
                         stiffness=zero(model.stiffness))


def build(name: str):
    """Model ``name`` from MJCF (needs mujoco); case_<name>: the case-study dict; robot_<name>:
    :func:`rigid_robot`."""
    import lie_opt

    if name.startswith("case_"):
        return lie_opt.models.case_study(name[len("case_"):])
    if name.startswith("robot_"):
        return rigid_robot(name[len("robot_"):])
    return lie_opt.models.two_link() if name == "two_link" else lie_opt.load_mjcf(xml_of(name))


def _to_plain(obj) -> dict:  # a Model or LoopClosure as numpy arrays and Python values
    # (without the MuJoCo source: the store serves machines without mujoco)
    return {f.name: [_to_plain(lp) for lp in getattr(obj, f.name)] if f.name == "loops" else
            getattr(obj, f.name) if f.metadata.get("static") else np.asarray(getattr(obj, f.name))
            for f in dataclasses.fields(obj) if f.name != "source"}


def _from_plain(d: dict):
    import jax.numpy as jnp

    from lie_opt import LoopClosure, Model

    arrays = lambda kw: {k: jnp.asarray(v) if isinstance(v, np.ndarray) else v for k, v in kw.items()}
    kw = dict(arrays(d), loops=tuple(LoopClosure(**arrays(lp)) for lp in d["loops"]))
    return Model(**{"tree_walk": "auto", **kw})  # a pickle without tree_walk gets the default


class ModelStore:
    """Models by name, built from MJCF, or loaded from an ``export-models`` folder (no mujoco)."""

    def __init__(self, folder=None):
        self.folder = None if folder is None else Path(folder)
        self.source = "mjcf" if folder is None else f"exported:{folder}"
        self._cache: dict[str, Any] = {}
        if self.folder is not None and not (self.folder / "index.json").is_file():
            raise SystemExit(f"--models {folder}: no index.json there (run export-models)")

    def get(self, name: str):
        if name in self._cache:
            return self._cache[name]
        if self.folder is None:
            obj = build(name)
        else:
            p = self.folder / f"{name}.pkl"
            if not p.is_file():
                raise KeyError(f"model {name!r} is not in {self.folder} (export-models on a machine with mujoco)")
            blob = pickle.loads(p.read_bytes())
            obj = _from_plain(blob["model"]) if blob["kind"] == "model" else \
                dict(blob["case"], model=_from_plain(blob["case"]["model"]))
        self._cache[name] = obj
        return obj


def export_models(folder, names: list[str]) -> dict:
    """Pickle each named model (arrays as numpy) into ``folder``, with an index.json."""
    import lie_opt

    folder, index = Path(folder), {}
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        obj = build(name)
        if isinstance(obj, dict):
            case = {k: np.asarray(v) if hasattr(v, "shape") else v for k, v in obj.items()}
            blob, n = dict(kind="case", case=dict(case, model=_to_plain(obj["model"]))), obj["model"].n
        else:
            blob, n = dict(kind="model", model=_to_plain(obj)), obj.n
        p = folder / f"{name}.pkl"
        p.write_bytes(pickle.dumps(dict(blob, schema=1), protocol=4))
        index[name] = dict(file=p.name, n=n, bytes=p.stat().st_size)
    write_json(folder / "index.json", dict(schema=1, models=index, made_on=lie_opt.machine_info()["cpu"], time_utc=utc()))
    return index


# ------------------------------------------------------------------------------ problems
def problem(store: ModelStore, name: str, K: int):
    """MinEffortProblem on model ``name``, 1 s, K control points: the two-link arm from
    (-pi/2, 0) to (pi/2, 0), other models between seeded random poses in [-0.5, 0.5]."""
    import lie_opt

    model = store.get(name)
    start, goal = ([-np.pi / 2, 0.0], [np.pi / 2, 0.0]) if name == "two_link" else \
        np.random.default_rng(7).uniform(-0.5, 0.5, (2, model.n))
    return lie_opt.MinEffortProblem(model, start=start, goal=goal, duration=1.0, num_control_points=K)


def case_problem(store: ModelStore, case: str):
    """The case study ``case`` (two_link, closed_chain, rower) as its MinEffortProblem."""
    import lie_opt

    cs = store.get(f"case_{case}")
    return lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                    int(cs["num_control_points"]), **cs["closed_kwargs"])
