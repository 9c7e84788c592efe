"""Tests for lie_opt.fused_vmap (lanes.py): a per-state pass evaluated entry by entry over the
batch, as one XLA program and as a Pallas kernel (run in JAX's interpreter on the CPU), against
the vmapped pass and its autodiff twin, on a serial chain with slides, a branched tree and the
two-link arm; folding; bad arguments."""

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie_opt
from lie_opt import autodiff as AD
from lie_opt.models.generators import random_chain_xml

from tolerances import assert_close
from trees import random_tree

MODELS = Path(lie_opt.__file__).parent / "models"


@functools.lru_cache(maxsize=None)
def model(name: str) -> lie_opt.Model:
    if name == "two_link":
        return lie_opt.load_mjcf(str(MODELS / "two_link.xml"))
    if name == "chain4":  # serial, hinges and slides
        return lie_opt.load_mjcf(random_chain_xml(4, seed=4, prismatic_fraction=0.5))
    if name == "tree":  # branched: parents (-1, 0, 1, 0), a slide on the second joint
        return random_tree([-1, 0, 1, 0], ["revolute", "prismatic", "revolute", "revolute"], seed=3)
    raise KeyError(name)


def batch(n: int, count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return tuple(jnp.asarray(rng.normal(size=(count, n))) for _ in range(4))


def id_pass(m, q, qd, qdd, f):
    return lie_opt.inverse_dynamics(m, q, qd, qdd, f)


def first_pass(m, q, qd, qdd):
    return lie_opt.inverse_dynamics_derivatives(m, q, qd, qdd)


def contracted_pass(m, q, qd, qdd, lam):
    return lie_opt.inverse_dynamics_contracted_hessian(m, q, qd, qdd, lam)


@pytest.mark.parametrize("name", ["chain4", "tree", "two_link"])
def test_fused_passes_equal_the_vmapped_passes_and_their_autodiff_twins(name):
    m = model(name)
    q, qd, qdd, lam = batch(m.n, 5)
    f = jnp.asarray(np.random.default_rng(1).normal(size=(5, m.n, 6)))  # (B, n, 6) wrenches
    fused = lambda fn: jax.jit(lie_opt.fused_vmap(fn, m, backend="xla"))

    tau = fused(id_pass)(q, qd, qdd, f)
    assert tau.shape == (5, m.n)
    assert_close(tau, jax.vmap(functools.partial(id_pass, m))(q, qd, qdd, f), "lanes_vs_vmap")

    got = fused(first_pass)(q, qd, qdd)
    ref = jax.vmap(lambda *s: AD.inverse_dynamics_derivatives_autodiff(m, *s))(q, qd, qdd)
    for g, r in zip(got, ref):
        assert g.shape == r.shape and g.dtype == r.dtype
        assert_close(g, r, "analytic_vs_autodiff")

    H = fused(contracted_pass)(q, qd, qdd, lam)
    assert H.shape == (5, 3 * m.n, 3 * m.n)
    assert_close(H, jax.vmap(functools.partial(contracted_pass, m))(q, qd, qdd, lam), "lanes_vs_vmap")
    ref = jax.vmap(lambda *s: AD.inverse_dynamics_contracted_hessian_autodiff(m, *s))(q, qd, qdd, lam)
    assert_close(H, ref, "analytic_vs_autodiff")


def test_fused_full_tensor_on_the_cpu_equals_autodiff():
    """The full tensor as a lane program where its pair products are gathered (the CPU's form,
    constant-index gathers), on the two-link arm, against the vmap and autodiff."""
    m = model("two_link")
    second = lambda mm, *s: lie_opt.inverse_dynamics_second_derivatives(mm, *s)
    with jax.default_device(jax.devices("cpu")[0]):  # the CPU's form also on a GPU host
        q, qd, qdd, _ = batch(m.n, 5)
        program = str(jax.make_jaxpr(functools.partial(second, m))(q[0], qd[0], qdd[0]))
        assert " gather[" in program  # the gathered form is the one traced
        T = jax.jit(lie_opt.fused_vmap(second, m, backend="xla"))(q, qd, qdd)
        ref = jax.vmap(functools.partial(second, m))(q, qd, qdd)
        ref_ad = jax.vmap(lambda *s: AD.inverse_dynamics_second_derivatives_autodiff(m, *s))(q, qd, qdd)
    assert_close(T, ref, "lanes_vs_vmap")
    assert_close(T, ref_ad, "analytic_vs_autodiff")


@pytest.mark.parametrize("name,kernel_ops", [("chain4", 1024), ("tree", 1024), ("chain4", 300)])
def test_pallas_kernel_in_the_interpreter_equals_the_vmapped_pass(name, kernel_ops):
    # 37 states in blocks of 16: three programs, the last one padded; kernel_ops=300 cuts each
    # pass into many kernels, whose live values cross the cuts through memory.
    m = model(name)
    q, qd, qdd, _ = batch(m.n, 37, seed=2)
    run = lambda fn: jax.jit(lie_opt.fused_vmap(fn, m, backend="pallas", block=16, kernel_ops=kernel_ops,
                                                interpret=True))
    id3 = lambda mm, a, b, c: lie_opt.inverse_dynamics(mm, a, b, c)
    assert_close(run(id3)(q, qd, qdd), jax.vmap(functools.partial(id3, m))(q, qd, qdd), "lanes_vs_vmap")
    for g, r in zip(run(first_pass)(q, qd, qdd), jax.vmap(functools.partial(first_pass, m))(q, qd, qdd)):
        assert g.shape == r.shape
        assert_close(g, r, "lanes_vs_vmap")


def test_pallas_cuts_carry_booleans_integers_and_inputs():
    # One operation per kernel: a comparison's booleans, integers and floats each cross a cut;
    # one input is boolean, one output an input passed through, one a constant.
    def fn(mm, q, on):
        pos = (q > 0.5) & on
        k = jnp.where(pos, 3, -2) * 7
        return jnp.where(pos, jnp.sin(q), q * q) + k, k, q, jnp.ones(2), pos

    m = model("two_link")
    (q,) = batch(2, 21)[:1]
    on = jnp.asarray(np.random.default_rng(5).random((21, 2)) < 0.7)  # a boolean input
    got = jax.jit(lie_opt.fused_vmap(fn, m, backend="pallas", block=8, kernel_ops=1, interpret=True))(q, on)
    ref = jax.vmap(functools.partial(fn, m))(q, on)
    for g, r in zip(got, ref):
        assert g.dtype == r.dtype and g.shape == r.shape
        np.testing.assert_array_equal(g, r)


def test_auto_backend_is_pallas_for_short_programs_on_a_gpu(monkeypatch):
    from lie_opt._src import lanes

    m = model("two_link")
    q, qd, qdd, _ = batch(m.n, 5)
    id3 = lambda mm, a, b, c: lie_opt.inverse_dynamics(mm, a, b, c)
    ref = jax.vmap(functools.partial(id3, m))(q, qd, qdd)
    kernels = []
    run_pallas = lanes._run_pallas
    monkeypatch.setattr(lanes, "_run_pallas", lambda *a: kernels.append(1) or run_pallas(*a))
    fused = lie_opt.fused_vmap(id3, m, block=8, interpret=True)
    assert_close(jax.jit(fused)(q, qd, qdd), ref, "lanes_vs_vmap")
    assert kernels == []  # a CPU: the XLA program
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert_close(fused(q, qd, qdd), ref, "lanes_vs_vmap")
    assert kernels == []  # the arrays live on the CPU
    assert_close(jax.jit(lambda *s: fused(*s))(q, qd, qdd), ref, "lanes_vs_vmap")  # traced anew
    assert kernels == [1]  # traced: the default backend, here a GPU
    monkeypatch.setattr(lanes, "AUTO_PALLAS_MAX_OPS", 10)  # a longer program: the XLA program
    assert_close(jax.jit(lambda *s: fused(*s))(q, qd, qdd), ref, "lanes_vs_vmap")
    assert kernels == [1]


def test_folding_drops_the_zeros_of_the_screws():
    # A hinge about z (S = e3) leaves fewer operations than one about a general axis.
    def arm(axis):
        return lie_opt.Model.build(
            [-1], ["revolute"], np.r_[axis, 0, 0, 0][None], np.eye(4)[None],
            np.asarray(lie_opt.lie.spatial_inertia(1.0, np.array([0.1, 0.0, 0.0]), 0.01 * np.eye(3)))[None])

    s = jax.ShapeDtypeStruct((1,), jnp.float64)
    id3 = lambda mm, a, b, c: lie_opt.inverse_dynamics(mm, a, b, c)
    general = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    assert lie_opt.count_lane_ops(id3, arm([0.0, 0.0, 1.0]), s, s, s) < lie_opt.count_lane_ops(id3, arm(general), s, s, s)


def test_bad_arguments_name_the_argument():
    m = model("two_link")
    id3 = lambda mm, a, b, c: lie_opt.inverse_dynamics(mm, a, b, c)
    with pytest.raises(ValueError, match="backend"):
        lie_opt.fused_vmap(id3, m, backend="cuda")
    with pytest.raises(ValueError, match="block"):
        lie_opt.fused_vmap(id3, m, block=48)
    with pytest.raises(ValueError, match="num_warps"):
        lie_opt.fused_vmap(id3, m, num_warps=0)
    with pytest.raises(ValueError, match="kernel_ops"):
        lie_opt.fused_vmap(id3, m, kernel_ops=0)
    with pytest.raises(TypeError, match="model"):
        lie_opt.fused_vmap(id3, "two_link")
    q, qd, qdd, _ = batch(m.n, 3)
    with pytest.raises(ValueError, match="leading batch axis"):
        lie_opt.fused_vmap(id3, m)(q, qd, qdd[:2])
    with pytest.raises(TypeError, match="model"):  # a traced model cannot be folded in
        jax.jit(lambda mm, *s: lie_opt.fused_vmap(id3, mm)(*s))(m, q, qd, qdd)
    picked = lambda mm, a: a[jnp.stack([(a[0] > 0).astype(jnp.int32), 0])]
    with pytest.raises(NotImplementedError, match="gather with state-dependent indices"):
        lie_opt.fused_vmap(picked, m)(q)
    looped = lambda mm, a: jax.lax.fori_loop(0, 3, lambda i, x: x * a, a)
    with pytest.raises(NotImplementedError, match="scan.*no lane form"):
        lie_opt.fused_vmap(looped, m)(q)


def _primitive_cases():
    """Per-state functions of one (6,) float state, each using shape and elementwise primitives
    as JAX defines them."""
    def ints(x):
        k = (10 * x).astype(jnp.int32)
        return (jax.lax.div(k, jnp.int32(3)) * 3 + (k & 6) - (k | 1) + (k ^ 5) + ~k).astype(x.dtype)

    return {
        "dot_general_batch_and_contracting_axes": lambda x: jnp.einsum(
            "bij,bjk->bik", x[:4].reshape(2, 2, 1) * x[2:], x[:4].reshape(2, 1, 2)).sum(0),
        "reshape_with_dimensions": lambda x: jax.lax.reshape(x.reshape(2, 3), (6,), dimensions=(1, 0)),
        "pad_negative_and_interior": lambda x: jax.lax.pad(x, x[0], ((-1, 2, 1),)),
        "strided_slice_and_reverse": lambda x: jnp.flip(x[::2]) + x[1::2],
        "select_on_a_lane_with_constant_cases": lambda x: jnp.where(x > 0, 1.0, 2.0) * x,
        "three_way_select": lambda x: jax.lax.select_n(jnp.clip(x, 0, 2).astype(jnp.int32), x, -x, x * x),
        "integer_division_and_bit_operations": ints,
        "reduce_sum_and_broadcast": lambda x: x.reshape(2, 3).sum(0)[None, :] * jnp.ones((2, 1)),
        "gather_of_rows": lambda x: x.reshape(3, 2)[np.array([[2, 0], [1, 1]])],
        "gather_out_of_bounds_filled_or_clipped": lambda x: (
            jnp.take(x, np.array([0, 5, 7, 12]), mode="fill", fill_value=-1.5)
            + jnp.take(x, np.array([2, 9, 1, 30]), mode="clip")),
        "gather_wrapped_and_remainders": lambda x: (
            jnp.take(x, np.array([-1, 7, 13, 2]), mode="wrap") * jnp.fmod(x[:4], 0.7)
            + jnp.remainder(-x[2:], 0.3) + (jnp.remainder((10 * x[:4]).astype(jnp.int32), 3)).astype(x.dtype)),
        "cumulative_sums": lambda x: (jnp.cumsum(x.reshape(2, 3), axis=1).ravel()
                                      + jax.lax.cumsum(x, reverse=True)),
        "elementwise": lambda x: jnp.sin(x) * jnp.cos(x) + jnp.square(x) - x / (1 + x * x) + x**3,
    }


@pytest.mark.parametrize("case", list(_primitive_cases()))
def test_each_primitive_lane_form_equals_jax(case):
    fn = _primitive_cases()[case]
    x = jnp.asarray(np.random.default_rng(7).normal(size=(9, 6)) * 2)
    got = jax.jit(lie_opt.fused_vmap(lambda m, s: fn(s), model("two_link"), backend="xla"))(x)
    ref = jax.vmap(fn)(x)
    assert got.dtype == ref.dtype
    assert_close(got, ref, "lanes_vs_vmap")
