"""Tests for lie_opt.spline (spline.py): the B-spline basis and its derivatives against
scipy.interpolate.BSpline, partition of unity, Gauss-Legendre quadrature, boundary conditions,
evaluation in physical time and its derivatives in the duration, the straight-line initial
guess, pytree and jit behaviour, and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

from lie_opt import spline as sp
import tolerances

# This file's tolerances, from tests/tolerances.py (the reasons are there).
TOL = {key: tolerances.TOL["spline_" + key] for key in ("basis", "quadrature", "boundary", "fd")}

CASES = [(3, 6), (3, 9), (3, 14), (4, 7), (4, 12), (5, 6), (5, 10)]  # (degree, K)


def _scipy_basis(knots: np.ndarray, degree: int, s: np.ndarray) -> np.ndarray:
    """(3, M, K) reference: one vector-valued BSpline whose coefficients are the identity."""
    num = len(knots) - degree - 1
    b = BSpline(knots, np.eye(num), degree)
    return np.stack([b(s), b.derivative(1)(s), b.derivative(2)(s)])


def _assert_close_scaled(actual, desired, tol):
    actual, desired = np.asarray(actual), np.asarray(desired)
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=tol * scale)


def _random_problem(rng, spline, num_joints=3):
    free = rng.normal(size=(spline.num_free, num_joints))
    start = rng.normal(size=(3, num_joints))
    goal = rng.normal(size=(3, num_joints))
    duration = rng.uniform(0.5, 3.0)
    return jnp.asarray(free), jnp.asarray(start), jnp.asarray(goal), jnp.asarray(duration)


# --------------------------------------------------------------------------------------------
# basis and quadrature


@pytest.mark.parametrize("degree,num", CASES)
def test_basis_matches_scipy(degree, num):
    spline = sp.make_spline(num_control_points=num, degree=degree)
    knots = np.asarray(spline.knots)
    assert knots.shape == (num + degree + 1,)
    assert spline.basis.shape == (3, spline.nodes.shape[0], num)
    ref = _scipy_basis(knots, degree, np.asarray(spline.nodes))
    for r in range(3):
        _assert_close_scaled(spline.basis[r], ref[r], TOL["basis"])

    s = np.concatenate([[0.0, 1.0], np.random.default_rng(num).uniform(size=50), knots])
    got, ref = sp.basis_at(spline, s), _scipy_basis(knots, degree, s)
    assert got.shape == (3, s.size, num)
    for r in range(3):
        _assert_close_scaled(got[r], ref[r], TOL["basis"])


@pytest.mark.parametrize("degree,num", CASES)
def test_partition_of_unity(degree, num):
    spline = sp.make_spline(num_control_points=num, degree=degree)
    s = np.linspace(0.0, 1.0, 37)
    for basis in (np.asarray(spline.basis), sp.basis_at(spline, s)):
        np.testing.assert_allclose(basis[0].sum(axis=1), 1.0, atol=1e-14)
        _assert_close_scaled(basis[1].sum(axis=1), 0.0 * basis[1][:, 0], TOL["basis"])
        _assert_close_scaled(basis[2].sum(axis=1), 0.0 * basis[2][:, 0], TOL["basis"])
        assert np.all(basis[0] >= -1e-15)


@pytest.mark.parametrize("nodes_per_span", [1, 2, 4, 5])
@pytest.mark.parametrize("degree,num", [(3, 9), (5, 11)])
def test_quadrature_exact_per_span(degree, num, nodes_per_span):
    spline = sp.make_spline(num_control_points=num, degree=degree, nodes_per_span=nodes_per_span)
    nodes = np.asarray(spline.nodes).reshape(spline.num_spans, nodes_per_span)
    weights = np.asarray(spline.weights).reshape(spline.num_spans, nodes_per_span)
    assert np.all(weights > 0)
    np.testing.assert_allclose(weights.sum(), 1.0, atol=TOL["quadrature"])
    breaks = np.linspace(0.0, 1.0, spline.num_spans + 1)
    for j, (a, b) in enumerate(zip(breaks[:-1], breaks[1:])):
        assert np.all((nodes[j] > a) & (nodes[j] < b))
        for p in range(2 * nodes_per_span):
            exact = (b ** (p + 1) - a ** (p + 1)) / (p + 1)
            np.testing.assert_allclose(
                np.sum(weights[j] * nodes[j] ** p), exact, atol=TOL["quadrature"]
            )


def test_quadrature_of_spline_squared():
    """Default cubic, 4 nodes per span: (q)^2, (dq/ds)^2, (d2q/ds2)^2 are integrated exactly."""
    spline = sp.make_spline(num_control_points=11, degree=3, nodes_per_span=4)
    c = np.random.default_rng(0).normal(size=11)
    knots = np.asarray(spline.knots)
    f = BSpline(knots, c, 3)
    # Reference: 20-point Gauss-Legendre per span, exact for the degree-6 piecewise polynomial.
    x, w = np.polynomial.legendre.leggauss(20)
    breaks = np.linspace(0.0, 1.0, spline.num_spans + 1)
    duration = 2.7
    for r in range(3):
        fr = f.derivative(r) if r else f
        ref = sum(
            0.5 * (b - a) * np.sum(w * fr(0.5 * (b - a) * x + 0.5 * (a + b)) ** 2)
            for a, b in zip(breaks[:-1], breaks[1:])
        )
        got = float(jnp.sum(spline.weights * (spline.basis[r] @ c) ** 2))
        np.testing.assert_allclose(got, ref, rtol=TOL["quadrature"])
    # Physical time: integral_0^T q(t)^2 dt = T * sum(w q^2).
    q, _, _ = sp.evaluate(spline, jnp.asarray(c)[:, None], duration)
    ref = duration * sum(
        0.5 * (b - a) * np.sum(w * f(0.5 * (b - a) * x + 0.5 * (a + b)) ** 2)
        for a, b in zip(breaks[:-1], breaks[1:])
    )
    np.testing.assert_allclose(duration * float(jnp.sum(spline.weights * q[:, 0] ** 2)), ref)


def test_spline_is_a_pytree():
    spline = sp.make_spline(num_control_points=8, degree=4, nodes_per_span=3)
    leaves, treedef = jax.tree_util.tree_flatten(spline)
    assert len(leaves) == 5 and all(isinstance(x, jax.Array) for x in leaves)
    again = jax.tree_util.tree_unflatten(treedef, leaves)
    assert (again.degree, again.num_control_points) == (4, 8)
    # Passed as a jit argument: static fields stay Python ints, slicing with them works.
    out = jax.jit(lambda s: sp.free_basis(s).sum())(spline)
    np.testing.assert_allclose(out, np.asarray(spline.basis)[:, :, 3:5].sum())


# --------------------------------------------------------------------------------------------
# boundary conditions, evaluation, derivatives


@pytest.mark.parametrize("degree,num", CASES)
def test_boundary_conditions(degree, num):
    spline = sp.make_spline(num_control_points=num, degree=degree)
    rng = np.random.default_rng(degree * 100 + num)
    for _ in range(3):
        free, start, goal, duration = _random_problem(rng, spline)
        ctrl = sp.control_points(spline, free, start, goal, duration)
        assert ctrl.shape == (num, 3)
        np.testing.assert_array_equal(sp.free_from_control_points(ctrl), free)
        ends = sp.basis_at(spline, [0.0, 1.0])
        q, qd, qdd = sp.evaluate(spline, ctrl, duration, basis=ends)
        for r, got in enumerate((q, qd, qdd)):
            # Round-off bound of the sum D^r q = sum_j D^r B_j c_j / T^r, which cancels.
            bound = np.abs(ends[r]) @ np.abs(np.asarray(ctrl)) / float(duration) ** r
            for end, want in ((0, start[r]), (1, goal[r])):
                err = np.abs(np.asarray(got[end]) - np.asarray(want))
                assert np.all(err <= TOL["boundary"] * np.maximum(1.0, bound[end])), (r, end, err)


def test_evaluate_physical_time_scaling():
    spline = sp.make_spline()
    free, start, goal, duration = _random_problem(np.random.default_rng(1), spline)
    ctrl = sp.control_points(spline, free, start, goal, duration)
    q, qd, qdd = sp.evaluate(spline, ctrl, duration)
    basis = np.asarray(spline.basis)
    np.testing.assert_allclose(q, basis[0] @ ctrl, rtol=1e-14)
    np.testing.assert_allclose(qd, basis[1] @ ctrl / duration, rtol=1e-13)
    np.testing.assert_allclose(qdd, basis[2] @ ctrl / duration**2, rtol=1e-13)
    # free_basis is d q_k / d free, joint by joint (the map is linear in free).
    def trajectory(f):
        return sp.evaluate(spline, sp.control_points(spline, f, start, goal, duration), duration)

    jac = jax.jacfwd(trajectory)(free)  # each (N, n, K - 6, n)
    fb = np.asarray(sp.free_basis(spline))
    assert fb.shape == (3, spline.nodes.shape[0], spline.num_free)
    for r in range(3):
        np.testing.assert_allclose(jac[r][:, 0, :, 0], fb[r] / duration**r, atol=1e-12)
        np.testing.assert_allclose(jac[r][:, 0, :, 1], 0.0, atol=0)


def _effort(spline, free, start, goal, duration):
    """A stand-in cost: T * sum_k w_k |qdd_k|^2 + T * sum_k w_k |qd_k|^2."""
    ctrl = sp.control_points(spline, free, start, goal, duration)
    _, qd, qdd = sp.evaluate(spline, ctrl, duration)
    return duration * jnp.sum(spline.weights[:, None] * (qdd**2 + qd**2))


def test_jit_and_grad_in_duration_match_finite_difference():
    spline = sp.make_spline(num_control_points=10, degree=4)
    free, start, goal, duration = _random_problem(np.random.default_rng(2), spline)
    cost = jax.jit(_effort)
    np.testing.assert_allclose(
        cost(spline, free, start, goal, duration),
        _effort(spline, free, start, goal, duration),
        rtol=1e-14,
    )
    g_duration = jax.jit(jax.grad(_effort, argnums=4))(spline, free, start, goal, duration)
    h = 1e-5
    fd = (cost(spline, free, start, goal, duration + h)
          - cost(spline, free, start, goal, duration - h)) / (2 * h)
    np.testing.assert_allclose(g_duration, fd, rtol=TOL["fd"])

    g_free = jax.jit(jax.grad(_effort, argnums=1))(spline, free, start, goal, duration)
    e = jnp.zeros_like(free).at[2, 1].set(1.0)
    fd = (cost(spline, free + h * e, start, goal, duration)
          - cost(spline, free - h * e, start, goal, duration)) / (2 * h)
    np.testing.assert_allclose(g_free[2, 1], fd, rtol=TOL["fd"])


def test_vmap_over_duration_traces():
    spline = sp.make_spline()
    free, start, goal, _ = _random_problem(np.random.default_rng(3), spline)
    durations = jnp.array([0.5, 1.0, 2.0])
    batched = jax.vmap(lambda t: _effort(spline, free, start, goal, t))(durations)
    single = jnp.stack([_effort(spline, free, start, goal, t) for t in durations])
    np.testing.assert_allclose(batched, single, rtol=1e-13)


# --------------------------------------------------------------------------------------------
# initial guess


@pytest.mark.parametrize("degree,num", CASES)
def test_linear_guess_reproduces_the_line(degree, num):
    spline = sp.make_spline(num_control_points=num, degree=degree)
    rng = np.random.default_rng(num + degree)
    q0, q1, duration = rng.normal(size=2), rng.normal(size=2), 1.7
    velocity = (q1 - q0) / duration
    start = jnp.asarray(np.stack([q0, velocity, np.zeros(2)]))
    goal = jnp.asarray(np.stack([q1, velocity, np.zeros(2)]))
    free = sp.linear_guess(spline, start, goal)
    assert free.shape == (spline.num_free, 2)
    # The free points are the line at the Greville abscissae ...
    knots = np.asarray(spline.knots)
    greville = np.array([knots[i + 1 : i + degree + 1].mean() for i in range(num)])
    np.testing.assert_allclose(free, q0 + greville[3:-3, None] * (q1 - q0), atol=1e-15)
    # ... and, with boundary values consistent with the line, the whole spline is the line.
    ctrl = sp.control_points(spline, free, start, goal, duration)
    np.testing.assert_allclose(ctrl, q0 + greville[:, None] * (q1 - q0), atol=1e-14)
    s = np.linspace(0.0, 1.0, 23)
    q, qd, qdd = sp.evaluate(spline, ctrl, duration, basis=sp.basis_at(spline, s))
    np.testing.assert_allclose(q, q0 + s[:, None] * (q1 - q0), atol=1e-14)
    np.testing.assert_allclose(qd, np.broadcast_to(velocity, qd.shape), atol=1e-13)
    np.testing.assert_allclose(qdd, 0.0, atol=1e-11)

    # At rest at both ends, only the boundary control points differ; the free part is the guess.
    rest = lambda q: jnp.asarray(np.stack([q, np.zeros(2), np.zeros(2)]))  # noqa: E731
    ctrl = sp.control_points(spline, free, rest(q0), rest(q1), duration)
    np.testing.assert_array_equal(sp.free_from_control_points(ctrl), free)
    np.testing.assert_allclose(ctrl[:3], np.broadcast_to(q0, (3, 2)), atol=1e-15)
    np.testing.assert_allclose(ctrl[-3:], np.broadcast_to(q1, (3, 2)), atol=1e-15)


# --------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(num_control_points=5), "num_control_points"),
        (dict(num_control_points=6, degree=6), "degree"),
        (dict(degree=2), "degree"),
        (dict(num_control_points=9.0), "num_control_points"),
        (dict(nodes_per_span=0), "nodes_per_span"),
    ],
)
def test_make_spline_rejects(kwargs, name):
    with pytest.raises(ValueError, match=name):
        sp.make_spline(**kwargs)


def test_entry_points_reject_bad_input():
    spline = sp.make_spline()
    free, start, goal, duration = _random_problem(np.random.default_rng(4), spline)
    cases = [
        ("free", lambda: sp.control_points(spline, free[:-1], start, goal, duration)),
        ("free", lambda: sp.control_points(spline, free[:, :2], start, goal, duration)),
        ("start", lambda: sp.control_points(spline, free, start[:2], goal, duration)),
        ("goal", lambda: sp.control_points(spline, free, start, goal[:, :2], duration)),
        ("duration", lambda: sp.control_points(spline, free, start, goal, 0.0)),
        ("duration", lambda: sp.control_points(spline, free, start, goal, -1.0)),
        ("duration", lambda: sp.control_points(spline, free, start, goal, jnp.ones(2))),
        ("start", lambda: sp.linear_guess(spline, start[0], goal)),
        ("goal", lambda: sp.linear_guess(spline, start, goal[:, :1])),
        ("ctrl", lambda: sp.evaluate(spline, free, duration)),
        ("basis", lambda: sp.evaluate(spline, jnp.zeros((9, 3)), duration, np.zeros((3, 4, 8)))),
        ("duration", lambda: sp.evaluate(spline, jnp.zeros((9, 3)), -2.0)),
        ("ctrl", lambda: sp.free_from_control_points(jnp.zeros((5, 2)))),
        ("s", lambda: sp.basis_at(spline, [0.5, 1.5])),
        ("s", lambda: sp.basis_at(spline, np.zeros((2, 2)))),
    ]
    for name, call in cases:
        with pytest.raises(ValueError, match=name):
            call()


def test_traced_duration_is_not_checked():
    """Under jit the sign of the duration is unknown at trace time: no error, a finite result."""
    spline = sp.make_spline()
    free, start, goal, _ = _random_problem(np.random.default_rng(5), spline)
    out = jax.jit(lambda t: _effort(spline, free, start, goal, t))(-1.0)
    assert np.isfinite(out)
