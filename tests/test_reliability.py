"""Reliability: the modified Newton direction on indefinite Hessians, line searches
that cannot decrease, a start at the optimum, and property-based invariants of the dynamics."""

from importlib import resources

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

import lie_opt
from lie_opt import lie
from lie_opt.models.generators import random_chain_xml
from lie_opt._src.solvers import backtrack, modified_newton_direction
from lie_opt.optimize import Status
from tolerances import TOL, assert_close

PI = np.pi


@pytest.fixture(scope="module")
def two_link():
    return lie_opt.load_mjcf(str(resources.files("lie_opt.models") / "two_link.xml"))


# ------------------------------------------------------------------ the solver's safeguards
@given(st.integers(0, 10_000))
@settings(max_examples=50, deadline=None)
def test_modified_newton_direction_descends_on_indefinite_hessians(seed):
    rng = np.random.default_rng(seed)
    P = 6
    Q, _ = np.linalg.qr(rng.normal(size=(P, P)))
    lam = rng.normal(size=P) * 10.0 ** rng.uniform(-6, 3, P)  # mixed signs, wide range
    H = Q @ np.diag(lam) @ Q.T
    g = rng.normal(size=P)
    d = np.asarray(modified_newton_direction(jnp.asarray(H), jnp.asarray(g), 1e-10))
    assert g @ d < 0
    if np.all(lam > 1e-8 * np.max(np.abs(lam))):  # positive definite: the plain Newton step
        np.testing.assert_allclose(d, -np.linalg.solve(H, g), rtol=1e-6)


def test_line_search_reports_failure_when_no_decrease_exists():
    f = lambda x: jnp.sum(x**2)
    x = jnp.array([1.0, -2.0])
    ascent = 2 * x  # the gradient itself: f increases for every step size
    a, _, ok = backtrack(f, x, f(x), -jnp.sum(ascent * ascent), ascent, jnp.array(1.0), 30)
    assert not bool(ok)


def test_problem_started_at_its_optimum_converges_at_iteration_zero(two_link):
    p = lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0)
    opt = lie_opt.solve(p)
    again = lie_opt.solve(p, init=opt.params)
    assert again.converged and int(again.iterations) <= 1


def test_nan_start_is_refused_eagerly_and_reported_under_jit(two_link):
    p = lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0)
    with pytest.raises(ValueError, match="start: contains NaN"):
        p.with_boundary(start=jnp.array([jnp.nan, 0.0]))
    solve = jax.jit(lambda s: lie_opt.solve(p.with_boundary(start=s), throw=False))
    r = solve(jnp.array([jnp.nan, 0.0]))
    assert int(r.status) == Status.NON_FINITE


# ------------------------------------------------------------------ Lie group numerics
@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-4, PI - 1e-7, PI - 1e-4])
def test_exp_log_roundtrip_and_finite_gradients(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    V = jnp.concatenate([angle * axis, jnp.array([0.2, -0.1, 0.4])])
    T = lie.exp(V)
    assert_close(lie.exp(lie.log(T)), T, "lie_identity", f"exp(log T) at angle {angle}")
    J_exp = jax.jacfwd(lie.exp)(V)
    J_log = jax.jacfwd(lie.log)(T)
    assert np.all(np.isfinite(J_exp)) and np.all(np.isfinite(J_log))


# ------------------------------------------------------------------ dynamics invariants
def _com_and_mass(model):
    G = np.asarray(model.inertias)
    m = G[:, 3, 3]
    r = np.stack([lie.vee(G[i, :3, 3:] / m[i]) if m[i] > 0 else np.zeros(3) for i in range(model.n)])
    return jnp.asarray(r), jnp.asarray(m)


def _energy(model, q, qd):
    """Kinetic plus potential energy (potential -sum m_i g . p_com,i)."""
    r, m = _com_and_mass(model)
    T = lie_opt.link_poses(model, q)
    p_com = jnp.einsum("nij,nj->ni", T[:, :3, :3], r) + T[:, :3, 3]
    M = lie_opt.mass_matrix(model, q)
    return 0.5 * qd @ M @ qd - jnp.sum(m * (p_com @ model.gravity))


@given(st.integers(0, 1000), st.integers(2, 5))
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_energy_balance_along_a_spline_motion(seed, n):
    """E(T) - E(0) = integral qd . tau dt (no damping), to quadrature accuracy."""
    model = lie_opt.load_mjcf(random_chain_xml(n, seed=seed))
    rng = np.random.default_rng(seed)
    p = lie_opt.MinEffortProblem(model, rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), 1.0,
                                 nodes_per_span=8)
    theta = p.initial_guess() + 0.2 * rng.normal(size=p.num_params)
    q, qd, qdd = p.trajectory(theta)
    tau = jax.vmap(lambda *x: lie_opt.inverse_dynamics(model, *x))(q, qd, qdd)
    work = jnp.sum(p.spline.weights * jnp.einsum("kn,kn->k", qd, tau)) * p.duration
    ends = lie_opt.spline.evaluate(p.spline, p.control_points(theta), p.duration,
                                   jnp.asarray(lie_opt.spline.basis_at(p.spline, np.array([0.0, 1.0]))))
    dE = _energy(model, ends[0][1], ends[1][1]) - _energy(model, ends[0][0], ends[1][0])
    assert_close(work, dE, "energy_balance", "work vs energy change")


@given(st.integers(0, 1000), st.integers(1, 8))
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_forward_dynamics_inverts_inverse_dynamics(seed, n):
    model = lie_opt.load_mjcf(random_chain_xml(n, seed=seed))
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.normal(size=(3, n))
    tau = lie_opt.inverse_dynamics(model, q, qd, qdd)
    assert_close(lie_opt.forward_dynamics(model, q, qd, tau), qdd, "forward_inverse_roundtrip",
                 "qdd")


@given(st.integers(0, 1000), st.integers(2, 5))
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_analytic_derivatives_equal_autodiff_on_random_models(seed, n):
    model = lie_opt.load_mjcf(random_chain_xml(n, seed=seed))
    rng = np.random.default_rng(seed)
    q, qd, qdd = rng.normal(size=(3, n))
    lam = rng.normal(size=n)

    @jax.jit  # one compile is ~4x faster than op-by-op dispatch of these recursions
    def both(model, q, qd, qdd, lam):
        return [(lie_opt.inverse_dynamics_derivatives(model, q, qd, qdd, method=m),
                 lie_opt.inverse_dynamics_contracted_hessian(model, q, qd, qdd, lam, method=m))
                for m in ("analytic", "autodiff")]

    (first, hess), (first_ad, hess_ad) = both(model, q, qd, qdd, lam)
    for a, b in zip(first, first_ad):
        assert_close(a, b, "analytic_vs_autodiff", "first derivatives")
    assert_close(hess, hess_ad, "analytic_vs_autodiff", "contracted Hessian")
