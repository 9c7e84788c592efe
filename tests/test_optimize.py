"""The minimum-effort problem and its solvers: derivatives of the cost, the paper's
two-link lift, MuJoCo replay of the optimized torques, batches against solo solves."""

from importlib import resources

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import lie_opt
from lie_opt.optimize import Status, SolveError
from tolerances import TOL, assert_close

PI = np.pi


@pytest.fixture(scope="module")
def two_link_xml():
    return str(resources.files("lie_opt.models") / "two_link.xml")


@pytest.fixture(scope="module")
def two_link(two_link_xml):
    return lie_opt.load_mjcf(two_link_xml)


@pytest.fixture(scope="module")
def lift(two_link):
    return lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0)


@pytest.fixture(scope="module")
def newton_solution(lift):
    return lie_opt.solve(lift, "newton")


# ------------------------------------------------------------------ cost derivatives
def _random_params(problem, seed):
    rng = np.random.default_rng(seed)
    return problem.initial_guess() + 0.3 * rng.normal(size=problem.num_params)


def _cost_by_autodiff(problem):
    """(J, grad J, Hess J) by jax.grad / jax.hessian of the plain cost, jitted (op-by-op dispatch
    of these is several times slower than one compile)."""
    return jax.jit(lambda th: (problem.cost(th), jax.grad(problem.cost)(th), jax.hessian(problem.cost)(th)))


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


# ------------------------------------------------------------------ the two-link lift
def test_newton_converges_like_the_paper(lift, newton_solution):
    r = newton_solution
    assert r.converged, r.message()
    assert r.grad_norm <= 1e-8 * r.cost
    assert 5 <= int(r.iterations) <= 25  # the paper reports 13
    _, g, H = lift.cost_grad_hessian(r.params)
    assert np.linalg.norm(g) <= 1e-8 * r.cost
    assert np.linalg.eigvalsh(np.asarray(H))[0] > 0  # a strict local minimum


def test_steepest_descent_is_far_from_converged_after_229_iterations(lift, newton_solution):
    r = lie_opt.solve(lift, "steepest_descent", max_iter=229, throw=False)
    assert int(r.status) == Status.MAX_ITERATIONS
    assert r.cost > newton_solution.cost * (1 + 1e-3)
    assert r.grad_norm > 1e3 * newton_solution.grad_norm


def test_bfgs_reaches_the_newton_optimum_in_more_iterations(lift, newton_solution):
    """The paper: BFGS gets close fast but needs many more iterations than Newton to finish.
    Its last step is one the zoom line search misses (|grad| 2.4e-5, strong-Wolfe point not
    found in max_ls steps); the Armijo fallback takes it, so it converges."""
    r = lie_opt.solve(lift, "bfgs", max_iter=400, throw=False)
    assert int(r.status) == Status.CONVERGED, r.message()
    assert float(r.cost) == pytest.approx(float(newton_solution.cost), rel=1e-9)
    assert int(r.iterations) > 2 * int(newton_solution.iterations)


def test_analytic_and_autodiff_give_the_same_optimum(lift, newton_solution):
    r = lie_opt.solve(lift, "newton", "autodiff")
    assert_close(r.params, newton_solution.params, "optimum_analytic_vs_autodiff", "optimum")


def test_solve_under_an_outer_jit_equals_the_eager_solve(lift, newton_solution):
    """solve is jittable end to end (a goal as a traced argument); inside jit it reports a status
    instead of raising."""
    solved = jax.jit(lambda goal: lie_opt.solve(lift.with_boundary(goal=goal), "newton"))(
        jnp.asarray([PI / 2, 0.0]))
    assert int(solved.status) == Status.CONVERGED
    assert int(solved.iterations) == int(newton_solution.iterations)
    assert_close(solved.params, newton_solution.params, "batch_vs_solo", "jitted vs eager optimum")


def test_throw_raises_a_readable_error(lift):
    with pytest.raises(SolveError, match="max_iter"):
        lie_opt.solve(lift, "steepest_descent", max_iter=3)
    with pytest.raises(ValueError, match="method"):
        lie_opt.solve(lift, "gradient_ascent")
    with pytest.raises(ValueError, match="matmul_precision"):
        lie_opt.solve(lift, matmul_precision="fp8")


def test_result_samples_the_trajectory(lift, newton_solution):
    s = newton_solution.sample(num=11)
    assert s["q"].shape == (11, 2) and s["tau"].shape == (11, 2)
    assert_close(s["q"][0], [-PI / 2, 0], "lie_identity", "start")
    assert_close(s["q"][-1], [PI / 2, 0], "lie_identity", "goal")
    assert_close(s["tau"], jax.vmap(lambda *x: lie_opt.inverse_dynamics(lift.dynamics.model, *x))(
        s["q"], s["qd"], s["qdd"]), "lie_identity", "torques")


def test_optimized_torques_replayed_in_mujoco_reproduce_the_motion(two_link_xml, newton_solution):
    """Open loop, RK4 at dt = 1e-3 with the torque at each step's midpoint (second order)."""
    mj = mujoco.MjModel.from_xml_path(two_link_xml)
    mj.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    mj.opt.timestep = dt = 1e-3
    d = mujoco.MjData(mj)
    steps = int(round(newton_solution.duration() / dt))
    tau = np.asarray(newton_solution.torques(t=(np.arange(steps) + 0.5) * dt))
    d.qpos[:] = [-PI / 2, 0.0]
    for k in range(steps):
        d.ctrl[:] = tau[k]
        mujoco.mj_step(mj, d)
    err = np.max(np.abs(d.qpos - [PI / 2, 0.0]))
    assert err < 1e-3, f"final joint error {err:.2e} rad"


# ------------------------------------------------------------------ batches
@pytest.mark.parametrize("B", [128, pytest.param(1024, marks=pytest.mark.slow)])
def test_batch_of_two_link_pairs_matches_solo_solves(lift, B):
    rng = np.random.default_rng(4)
    starts = rng.uniform(-PI, PI, (B, 2))
    goals = rng.uniform(-PI, PI, (B, 2))
    res = lie_opt.solve_batch(lift, starts, goals, max_iter=60)
    assert res.cost.shape == (B,)
    assert np.mean(np.asarray(res.status) == Status.CONVERGED) > 0.98
    for i in rng.choice(B, 3, replace=False):
        solo = lie_opt.solve(lift.with_boundary(starts[i], goals[i]), max_iter=60, throw=False)
        assert int(solo.status) == int(res.status[i])
        assert_close(res.params[i], solo.params, "batch_vs_solo", f"member {i}")


@pytest.mark.parametrize("B", [16, pytest.param(256, marks=pytest.mark.slow)])
def test_batch_of_seven_joint_pairs(B):
    from lie_opt.models.generators import random_chain_xml

    model = lie_opt.load_mjcf(random_chain_xml(7, seed=5, prismatic_fraction=0.0))
    rng = np.random.default_rng(5)
    starts, goals = rng.uniform(-1, 1, (2, B, 7))
    p = lie_opt.MinEffortProblem(model, starts[0], goals[0], 1.0, num_control_points=8)
    res = lie_opt.solve_batch(p, starts, goals, max_iter=40)
    assert np.mean(np.asarray(res.status) == Status.CONVERGED) > 0.9
    for i in (0, B - 1):
        solo = lie_opt.solve(p.with_boundary(starts[i], goals[i]), max_iter=40, throw=False)
        assert int(solo.status) == int(res.status[i])
        assert_close(res.params[i], solo.params, "batch_vs_solo", f"member {i}")


def test_bad_members_do_not_spoil_a_batch(lift):
    """10% of 256 members get NaN starts or far-away goals (which exhaust the iteration budget or
    fail otherwise); every other member's result is bit-for-bit the clean batch's."""
    rng = np.random.default_rng(6)
    B = 256
    starts = rng.uniform(-PI, PI, (B, 2))
    goals = rng.uniform(-PI, PI, (B, 2))
    clean = lie_opt.solve_batch(lift, starts, goals, max_iter=30)
    bad = rng.choice(B, B // 10, replace=False)
    starts_bad, goals_bad = starts.copy(), goals.copy()
    starts_bad[bad[::2]] = np.nan
    goals_bad[bad[1::2]] = 1e4
    dirty = lie_opt.solve_batch(lift, starts_bad, goals_bad, max_iter=30)
    st = np.asarray(dirty.status)
    assert np.all(st[bad[::2]] == Status.NON_FINITE)
    assert np.all(np.isfinite(np.asarray(dirty.cost)[bad[1::2]]))
    good = np.setdiff1d(np.arange(B), bad)
    np.testing.assert_array_equal(np.asarray(dirty.params)[good], np.asarray(clean.params)[good])
    np.testing.assert_array_equal(st[good], np.asarray(clean.status)[good])
    np.testing.assert_array_equal(np.asarray(dirty.iterations)[good],
                                  np.asarray(clean.iterations)[good])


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
