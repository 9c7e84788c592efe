"""Tests for lie_opt.MinEffortProblem (problem.py): the cost, gradient and exact and
Gauss-Newton Hessians against autodiff of costs assembled here from public pieces and against
finite differences; free final time and user cost terms; sampled motions against scipy's
B-splines and MuJoCo's inverse dynamics; bad arguments."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.interpolate import BSpline

import lie_opt
from tolerances import assert_close

PI = np.pi


def _random_params(problem, seed):
    rng = np.random.default_rng(seed)
    return problem.initial_guess() + 0.3 * rng.normal(size=problem.num_params)


def _cost_by_autodiff(problem):
    """(J, grad J, Hess J) by jax.grad / jax.hessian of the plain cost, jitted (op-by-op dispatch
    of these is several times slower than one compile)."""
    return jax.jit(lambda th: (problem.cost(th), jax.grad(problem.cost)(th), jax.hessian(problem.cost)(th)))


# ------------------------------------------------------------------ cost derivatives
@pytest.mark.parametrize("derivatives", ["analytic", "autodiff"])
def test_cost_gradient_and_hessian_match_autodiff_of_the_cost(lift, derivatives):
    theta = _random_params(lift, 0)
    J, g, H = jax.jit(lambda th: lift.cost_grad_hessian(th, derivatives))(theta)
    J_ad, g_ad, H_ad = _cost_by_autodiff(lift)(theta)
    assert_close(J, J_ad, "analytic_vs_autodiff", "cost")
    assert_close(g, g_ad, "analytic_vs_autodiff", "gradient")
    assert_close(H, H_ad, "analytic_vs_autodiff", "Hessian")


def test_gauss_newton_drops_only_the_second_order_torque_term(lift):
    theta = _random_params(lift, 1)
    _, _, H = lift.cost_grad_hessian(theta)
    _, _, H_gn = lift.cost_grad_hessian(theta, hessian="gauss_newton")
    assert np.all(np.linalg.eigvalsh(np.asarray(H_gn)) > -1e-9)  # J^T W J is PSD
    assert np.max(np.abs(H - H_gn)) > 1e-3 * np.max(np.abs(H))  # the term is not negligible


@jax.jit
def _gauss_newton_reference(problem, theta):
    """The cost J = T sum_k w_k tau_k^T W tau_k written here from public pieces (the spline
    samples, the dynamics' torques, the weight), and by autodiff: its Hessian, and the Hessian
    of the same cost with the torques replaced by their linearization at theta (autodiff
    Jacobians), which is the Gauss-Newton matrix. Also the library's exact and Gauss-Newton
    Hessians, analytic and autodiff."""
    n = problem.num_coordinates
    W, w, T = problem.weight, problem.spline.weights, problem.duration

    def samples(th):
        return jnp.concatenate(problem.trajectory(th), axis=1)  # (N, 3n) rows x = (q, qd, qdd)

    def tau_of(x):
        return problem.dynamics.torques(x[:n], x[n : 2 * n], x[2 * n :])

    def effort(tau):
        return T * jnp.sum(w * jnp.einsum("ki,ij,kj->k", tau, W, tau))

    X0 = samples(theta)
    tau0 = jax.vmap(tau_of)(X0)
    D0 = jax.vmap(jax.jacfwd(tau_of))(X0)
    exact = lambda th: effort(jax.vmap(tau_of)(samples(th)))
    linear = lambda th: effort(tau0 + jnp.einsum("kix,kx->ki", D0, samples(th) - X0))
    lib = {(d, h): problem.cost_grad_hessian(theta, d, h)
           for d in ("analytic", "autodiff") for h in ("exact", "gauss_newton")}
    return exact(theta), problem.cost(theta), jax.hessian(exact)(theta), jax.hessian(linear)(theta), lib


def test_gauss_newton_equals_the_hessian_of_linearized_torques(two_link):
    """hessian="gauss_newton" = the Hessian with tau(x) replaced by tau(x0) + D(x0)(x - x0), and
    exact - Gauss-Newton = the second-order torque term, both assembled independently by
    autodiff (a weighted problem, so that W enters)."""
    p = lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, weight=[1.0, 2.5])
    theta = _random_params(p, 1)
    J_here, J, H_ref, H_gn_ref, lib = _gauss_newton_reference(p, theta)
    assert_close(J_here, J, "analytic_vs_autodiff", "cost assembled here vs problem.cost")
    for d in ("analytic", "autodiff"):
        H, H_gn = lib[d, "exact"][2], lib[d, "gauss_newton"][2]
        assert_close(H, H_ref, "analytic_vs_autodiff", f"{d} exact Hessian")
        assert_close(H_gn, H_gn_ref, "analytic_vs_autodiff", f"{d} Gauss-Newton Hessian")
        assert_close(H - H_gn, H_ref - H_gn_ref, "analytic_vs_autodiff",
                     f"{d} second-order torque term")
        assert_close(lib[d, "gauss_newton"][1], lib[d, "exact"][1], "analytic_vs_autodiff",
                     f"{d} gradient unchanged by the Hessian choice")
    assert np.max(np.abs(H_ref - H_gn_ref)) > 1e-3 * np.max(np.abs(H_ref))


def test_gradient_matches_finite_differences(lift):
    theta = _random_params(lift, 2)
    _, g = lift.cost_and_grad(theta)
    h = 1e-6
    fd = np.array([(lift.cost(theta + h * e) - lift.cost(theta - h * e)) / (2 * h)
                   for e in np.eye(lift.num_params)])
    assert_close(g, fd, "finite_difference", "gradient vs central differences")


def test_free_time_and_user_terms_have_exact_derivatives(two_link):
    power = lambda t, q, qd, qdd, tau: 0.1 * (qd @ tau) ** 2 + 0.01 * t * jnp.sum(q**2)
    p = lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.2, free_time=True,
                                 time_weight=30.0, terms=(power,),
                                 torque_limits=[15.0, 15.0])
    theta = _random_params(p, 3)
    J, g, H = jax.jit(p.cost_grad_hessian)(theta)
    _, g_ad, H_ad = _cost_by_autodiff(p)(theta)
    assert_close(g, g_ad, "analytic_vs_autodiff", "free-time gradient")
    assert_close(H, H_ad, "analytic_vs_autodiff", "free-time Hessian")
    r = lie_opt.solve(p, "newton")
    assert r.converged and r.duration() != pytest.approx(1.2)


# ------------------------------------------------------------------ sampled motions
def test_sample_matches_scipy_bspline_and_mj_inverse(two_link, two_link_xml):
    """problem.sample of a free-time problem (T = duration * exp(theta[-1])) at random
    parameters: q, qd, qdd against scipy's BSpline of the control points on t / T, the torques
    against mj_inverse at those states, and the spline's boundary states."""
    p = lie_opt.MinEffortProblem(two_link, [[-1.0, 0.2], [0.5, 0.0], [0.0, 1.0]], [0.7, -0.4], 0.8,
                                 free_time=True)
    theta = _random_params(p, 4).at[-1].set(0.3)
    T = 0.8 * np.exp(0.3)
    t = np.linspace(0.0, T, 13)
    s = p.sample(theta, t)
    curve = BSpline(np.asarray(p.spline.knots), np.asarray(p.control_points(theta)), p.spline.degree)
    ref = [curve(t / T), curve.derivative(1)(t / T) / T, curve.derivative(2)(t / T) / T**2]
    for key, want in zip(("q", "qd", "qdd"), ref):
        assert_close(s[key], want, "spline_basis", f"sampled {key} vs scipy BSpline")
        assert_close(s[key + "_all"], want, "lie_identity", f"{key}_all of a tree")
    assert_close(np.stack([r[0] for r in ref]), [[-1.0, 0.2], [0.5, 0.0], [0.0, 1.0]],
                 "spline_boundary", "start state")
    assert_close(np.stack([r[-1] for r in ref]), [[0.7, -0.4], [0.0, 0.0], [0.0, 0.0]],
                 "spline_boundary", "goal state")
    mj = mujoco.MjModel.from_xml_path(two_link_xml)
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d = mujoco.MjData(mj)
    tau = np.empty((len(t), 2))
    for k in range(len(t)):
        d.qpos[:], d.qvel[:], d.qacc[:] = ref[0][k], ref[1][k], ref[2][k]
        mujoco.mj_inverse(mj, d)
        tau[k] = d.qfrc_inverse
    assert_close(s["tau"], tau, "id_vs_mujoco", "sampled torques vs mj_inverse")
    assert np.all(s["status"] == 0)


# ------------------------------------------------------------------ bad input
def test_bad_problem_arguments_name_the_argument(two_link):
    with pytest.raises(ValueError, match="duration"):
        lie_opt.MinEffortProblem(two_link, [0, 0], [1, 1], -1.0)
    with pytest.raises(ValueError, match="start"):
        lie_opt.MinEffortProblem(two_link, [0, 0, 0], [1, 1], 1.0)
    with pytest.raises(ValueError, match="start"):
        lie_opt.MinEffortProblem(two_link, [np.nan, 0], [1, 1], 1.0)
    with pytest.raises(ValueError, match="num_control_points"):
        lie_opt.MinEffortProblem(two_link, [0, 0], [1, 1], 1.0, num_control_points=5)
    with pytest.raises(ValueError, match="weight"):
        lie_opt.MinEffortProblem(two_link, [0, 0], [1, 1], 1.0, weight=[1.0, -1.0])
    # a negative penalty weight would reward breaking the limits: refused, as NaN is
    for name, value in [("limit_weight", -1.0), ("limit_weight", np.nan), ("time_weight", -100.0),
                        ("time_weight", np.inf), ("limit_weight", [1.0, 2.0])]:
        with pytest.raises(ValueError, match=name):
            lie_opt.MinEffortProblem(two_link, [0, 0], [1, 1], 1.0, torque_limits=[1, 1],
                                     free_time=True, **{name: value})
    with pytest.raises(ValueError, match="f_ext: expected finite"):
        lie_opt.MinEffortProblem(two_link, [0, 0], [1, 1], 1.0, f_ext=np.full((2, 6), np.nan))
    # values that are not numbers, and arguments of the wrong kind
    args = dict(model=two_link, start=[0, 0], goal=[1, 1], duration=1.0)
    for name, value, message in [
        ("duration", None, "duration: expected real numbers"), ("duration", 1 + 1j, "duration"),
        ("start", "ab", "start: expected real numbers"), ("start", [[1], [1, 2]], "start"),
        ("goal", [1j, 0], "goal"), ("model", None, "model: expected a lie_opt.Model"),
        ("terms", lambda *a: 0.0, "terms: expected a sequence of callables"),
        ("free_time", "no", "free_time: expected True or False"), ("joint_limits", 1, "joint_limits"),
    ]:
        with pytest.raises(ValueError, match=message):
            lie_opt.MinEffortProblem(**{**args, name: value})
    with pytest.raises(ValueError, match="duration: expected real numbers"):
        lie_opt.MinEffortProblem(**args).with_boundary(duration="1")


def test_closed_chain_cost_hessian_shares_terms_exactly(four_bar):
    """The closed chain's cost Hessian, assembled with the shared first- and second-order terms
    (ClosedChainDynamics.torques_jacobian_and_hessian), against jax.hessian of the cost itself,
    central differences of the analytic gradient, and the two separate passes it replaces; on a
    weighted, redundantly actuated four-bar with an applied torque."""
    dyn = lie_opt.ClosedChainDynamics(four_bar.replace(actuated=(0, 2)), independent=("crank",),
                                      weight=[1.0, 3.0], applied_torques={"coupler": 0.3})
    p = lie_opt.MinEffortProblem(four_bar, [0.0], [0.5], 1.0, 7, dynamics=dyn, weight=[1.0, 3.0])
    theta = p.initial_guess() + 0.05 * np.random.default_rng(2).normal(size=p.num_params)
    cgh = jax.jit(lambda th: p.cost_grad_hessian(th))
    _, _, H = cgh(theta)
    assert_close(H, jax.jit(jax.hessian(p.cost))(theta), "closed_analytic_vs_autodiff",
                 "cost Hessian vs jax.hessian(cost)")
    grad = lambda th: cgh(th)[1]  # the analytic gradient, from the same compiled program
    h = 1e-6
    fd = np.stack([(grad(theta + h * e) - grad(theta - h * e)) / (2 * h) for e in np.eye(theta.size)])
    assert_close(H, fd, "finite_difference", "cost Hessian vs central differences of the gradient")
    x = jnp.asarray([0.1, 0.4, -0.3])
    lam = jnp.asarray([0.7, -1.2])
    passes = jax.jit(lambda x: (  # the shared-terms pass and the two separate ones, one program
        dyn.torques_jacobian_and_hessian(x[:1], x[1:2], x[2:], lambda t, d: lam),
        dyn.torques_and_jacobian(x[:1], x[1:2], x[2:]), dyn.contracted_hessian(x[:1], x[1:2], x[2:], lam)))
    (tau, D, Hs), (tau2, D2), H2 = passes(x)
    assert_close(Hs, H2, "closed_analytic_vs_autodiff", "shared terms = separate contracted pass")
    assert_close(D, D2, "closed_analytic_vs_autodiff", "shared terms = separate first-order pass")
    assert_close(tau, tau2, "closed_analytic_vs_autodiff", "torques")
