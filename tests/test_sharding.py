"""solve_batch across devices: on 4 CPU devices simulated in a fresh process, the
sharded batch (padded to a multiple of 4) equals the unsharded one, in the caller's order."""

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from importlib import resources
    import lie_opt
    from jax.sharding import Mesh

    assert len(jax.devices()) == 4, jax.devices()
    model = lie_opt.load_mjcf(str(resources.files("lie_opt.models") / "two_link.xml"))
    p = lie_opt.MinEffortProblem(model, [-1.0, 0.0], [1.0, 0.0], 1.0)
    rng = np.random.default_rng(0)
    B = 38  # not a multiple of 4: exercises the padding
    starts, goals = rng.uniform(-3, 3, (2, B, 2))
    starts[5] = np.nan  # a failed member stays failed, in its place
    ref = lie_opt.solve_batch(p, starts, goals, max_iter=40)
    for devices in ("all", Mesh(np.array(jax.devices()[:2]), ("b",))):
        sh = lie_opt.solve_batch(p, starts, goals, max_iter=40, devices=devices)
        assert sh.params.shape == ref.params.shape
        np.testing.assert_array_equal(np.asarray(sh.status), np.asarray(ref.status))
        np.testing.assert_allclose(np.asarray(sh.params), np.asarray(ref.params), rtol=1e-9, atol=1e-9)
        # Iteration counts may differ by a step where |grad| lands on the tolerance within
        # rounding (per-device kernels sum in another order); costs agree to rounding.
        np.testing.assert_allclose(np.asarray(sh.cost), np.asarray(ref.cost), rtol=1e-12)
        assert sh.sample(num=3, i=7)["q"].shape == (3, 2)
    assert int(ref.status[5]) == int(lie_opt.Status.NON_FINITE)
    print("SHARDED_OK")
    """
)


def test_sharded_batch_equals_unsharded_on_four_cpu_devices():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and "SHARDED_OK" in out.stdout, out.stderr[-3000:]
