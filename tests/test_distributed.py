"""solve_batch over a mesh spanning processes: two local CPU processes joined by
``jax.distributed.initialize`` (gloo collectives) each solve the same batch with devices="all"
and get the whole batch back, equal to a one-process solve in the test process.

The worker runs this file as a script: ``python tests/test_distributed.py worker PORT ID OUT``.
"""

import os
import socket
import subprocess
import sys
import time

import numpy as np

NUM_PROCESSES = 2
MAX_ITER = 40
TIMEOUT_S = 240
FIELDS = ("cost", "status", "iterations", "params", "grad_norm")


def _batch():
    """The two-link lift with 5 members (padded to 6 on two devices); member 3 starts at NaN
    (NON_FINITE, in its place)."""
    import lie_opt

    rng = np.random.default_rng(7)
    starts, goals = rng.uniform(-2.5, 2.5, (2, 5, 2))
    starts[3] = np.nan
    durations = np.array([1.0, 1.2, 0.8, 1.0, 1.1])
    problem = lie_opt.MinEffortProblem(lie_opt.models.two_link(), starts[0], goals[0], 1.0,
                                       num_control_points=8)
    return problem, starts, goals, durations


def _solve(**kw):
    import lie_opt

    problem, starts, goals, durations = _batch()
    return lie_opt.solve_batch(problem, starts, goals, durations, max_iter=MAX_ITER, **kw)


def _worker(port: int, process_id: int, out: str) -> None:
    """One process of the run: the launcher's set-up, then solve_batch on the global mesh."""
    os.environ["JAX_PLATFORMS"] = "cpu"
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}",
                               num_processes=NUM_PROCESSES, process_id=process_id)
    assert jax.process_count() == NUM_PROCESSES and len(jax.devices()) > len(jax.local_devices())
    res = _solve(devices="all")
    arrays = {f: getattr(res, f) for f in FIELDS}
    assert all(a.is_fully_addressable for a in arrays.values())
    assert res.problem.start.shape == (5, 3, 2)
    np.savez(out, **{f: np.asarray(a) for f, a in arrays.items()})
    jax.distributed.shutdown()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_workers(tmp_path) -> list[str]:
    """Start the processes, wait for all (killing the rest once one fails or time runs out)
    and return their npz paths."""
    port = _free_port()
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split()
                     if "xla_force_host_platform_device_count" not in f)
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1", LIE_OPT_NO_CACHE="1",
               XLA_FLAGS=flags)
    outs, logs, procs = [], [], []
    for i in range(NUM_PROCESSES):
        outs.append(str(tmp_path / f"result{i}.npz"))
        logs.append(open(tmp_path / f"log{i}.txt", "w+"))
        procs.append(subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "worker", str(port), str(i), outs[-1]],
            stdout=logs[-1], stderr=subprocess.STDOUT, env=env))
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while any(p.poll() is None for p in procs):
            failed = any(p.poll() not in (None, 0) for p in procs)
            if failed or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    report = []
    for i, (p, log) in enumerate(zip(procs, logs)):
        log.seek(0)
        report.append(f"--- process {i}: exit {p.returncode}\n{log.read()[-3000:]}")
        log.close()
    assert all(p.returncode == 0 for p in procs), "\n".join(report)
    return outs


def test_two_processes_solve_the_batch_of_a_one_process_run(tmp_path):
    """Both processes hold the whole batch, identical to each other and, in member order, to a
    one-process solve_batch: costs to 1e-10 relative, the same statuses and iteration counts."""
    import lie_opt

    outs = _run_workers(tmp_path)
    ref = _solve()
    got = [np.load(f) for f in outs]
    for f in FIELDS:
        np.testing.assert_array_equal(got[0][f], got[1][f], err_msg=f)
    for g in got:
        np.testing.assert_array_equal(g["status"], np.asarray(ref.status))
        np.testing.assert_array_equal(g["iterations"], np.asarray(ref.iterations))
        np.testing.assert_allclose(g["cost"], np.asarray(ref.cost), rtol=1e-10)
        np.testing.assert_allclose(g["params"], np.asarray(ref.params), rtol=1e-9, atol=1e-9)
    status = got[0]["status"]
    assert status[3] == lie_opt.Status.NON_FINITE
    assert np.all(np.delete(status, 3) == lie_opt.Status.CONVERGED), status


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "worker":
        _worker(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
    else:
        sys.exit(f"usage: python {sys.argv[0]} worker PORT PROCESS_ID OUT.npz")
