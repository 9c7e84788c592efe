"""Derivatives of solves (implicit differentiation at the optimum): jax.grad, jax.jacobian and
jax.jvp through solve and solve_batch with respect to boundary values, the duration and model
numbers, against central finite differences of re-solves; open and closed chains; NaN for a
member that did not converge."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie_opt
from lie_opt.models.generators import four_bar_xml
from tolerances import assert_close

PI = np.pi
H = 1e-5  # central differences of re-solves: truncation O(H^2) against solve tolerance / H


@pytest.fixture(scope="module")
def lift():
    model = lie_opt.models.two_link()
    return model, lie_opt.MinEffortProblem(model, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, 9)


def _central(f, x):
    x = np.asarray(x, dtype=float)
    return np.stack([(f(x + H * e) - f(x - H * e)) / (2 * H) for e in np.eye(x.size)], -1)


def test_grad_of_the_optimal_effort_matches_finite_differences_of_re_solves(lift):
    """p = (goal (2,), duration, mass scale of link 2, length of link 1): grad J*(p)."""
    model, problem = lift

    def optimal_effort(p):
        m = model.replace(inertias=model.inertias.at[1].multiply(p[3]),
                          home=model.home.at[1, 0, 3].set(p[4]))
        pr = problem.with_model(m).with_boundary(goal=p[:2], duration=p[2])
        return lie_opt.solve(pr, "newton", gtol=1e-12, atol=1e-9, throw=False).cost

    p0 = np.array([PI / 2, 0.0, 1.0, 1.0, float(model.home[1, 0, 3])])
    grad = np.asarray(jax.jit(jax.grad(optimal_effort))(p0))
    fd = _central(jax.jit(optimal_effort), p0)
    assert_close(grad, fd, "implicit_vs_resolve_fd", "grad of the optimal effort")
    assert np.all(np.abs(grad) > 1.0)  # every parameter matters here: not a vacuous match


def test_jacobian_and_jvp_of_the_optimal_parameters(lift):
    _, problem = lift
    params = jax.jit(lambda goal: lie_opt.solve(problem.with_boundary(goal=goal), gtol=1e-12,
                                                atol=1e-9, throw=False).params)
    g0 = np.array([PI / 2, 0.0])
    jac = np.asarray(jax.jit(jax.jacobian(params))(g0))
    fd = _central(params, g0)
    assert_close(jac, fd, "implicit_params_vs_resolve_fd", "d theta* / d goal")
    u = np.array([0.3, -0.7])
    _, tangent = jax.jvp(params, (g0,), (u,))
    assert_close(tangent, jac @ u, "analytic_vs_autodiff", "jvp = jacobian . u")


def test_grad_through_a_closed_chain_solve():
    """A four-bar (crank actuated): the optimal effort's derivative in the goal and in the
    coupler's length (a home frame the loop closure depends on, through the dependent solve's
    implicit-function rule)."""
    model = lie_opt.load_mjcf(four_bar_xml())
    problem = lie_opt.MinEffortProblem(model, [0.0], [0.6], 1.0, 7)
    link = 1  # the coupler's frame on the crank: the crank's length
    axis = int(np.argmax(np.abs(np.asarray(model.home[link, :3, 3]))))

    def optimal_effort(p):
        m = model.replace(home=model.home.at[link, axis, 3].set(p[1]))
        pr = problem.with_model(m).with_boundary(goal=p[:1])
        return lie_opt.solve(pr, gtol=1e-12, atol=1e-10, throw=False).cost

    p0 = np.array([0.6, float(model.home[link, axis, 3])])
    grad = np.asarray(jax.jit(jax.grad(optimal_effort))(p0))
    fd = _central(jax.jit(optimal_effort), p0)
    assert_close(grad, fd, "implicit_vs_resolve_fd", "closed chain: goal and crank length")


def test_grad_through_solve_batch_is_per_member_and_nan_where_not_converged(lift):
    """Gradients of a batch's optimal efforts are the members' solo gradients; a member that
    failed (a NaN start: NON_FINITE) gets NaN and leaves the others finite."""
    _, problem = lift
    rng = np.random.default_rng(4)
    starts = rng.uniform(-1, 1, (3, 2))
    starts[2, 0] = np.nan
    goals = rng.uniform(-1, 1, (3, 2))
    kw = dict(gtol=1e-12, atol=1e-9)
    batch = jax.jit(lambda g: lie_opt.solve_batch(problem, starts, g, **kw))
    assert [int(s) for s in batch(goals).status] == [0, 0, int(lie_opt.Status.NON_FINITE)]
    grad = np.asarray(jax.jit(jax.grad(lambda g: jnp.sum(jnp.where(
        jnp.arange(3) < 2, batch(g).cost, 0.0))))(goals))
    solo = jax.jit(jax.grad(lambda s, g: lie_opt.solve(
        problem.with_boundary(start=s, goal=g), throw=False, **kw).cost, argnums=1))
    for i in range(2):
        assert_close(grad[i], solo(starts[i], goals[i]), "batch_vs_solo", f"member {i}")
    per_member = jax.jit(jax.jacobian(lambda g: batch(g).cost))(goals)  # (3, 3, 2)
    assert np.all(np.isnan(np.asarray(per_member)[2, 2]))
    assert np.all(np.isfinite(np.asarray(per_member)[:2, :2]))


def test_grad_with_respect_to_the_whole_problem_and_a_traced_model(lift):
    """jax.grad of the optimal effort with respect to the problem pytree itself (here: its
    weight W) matches re-solves; a tree problem can be built from a traced model; a closed
    chain asks for with_model instead."""
    model, _ = lift
    problem = lie_opt.MinEffortProblem(model, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, 9, weight=[1.0, 2.0])
    effort = jax.jit(lambda p: lie_opt.solve(p, gtol=1e-12, atol=1e-9, throw=False).cost)
    g = jax.jit(jax.grad(effort))(problem)
    assert isinstance(g, lie_opt.MinEffortProblem)
    w22 = lambda w: effort(problem.with_weight(np.diag([1.0, w])))
    fd = (w22(2.0 + H) - w22(2.0 - H)) / (2 * H)
    assert_close(g.weight[1, 1], fd, "implicit_vs_resolve_fd", "d J* / d W_22")

    def built_inside(s):
        m = model.replace(inertias=model.inertias * s)
        p = lie_opt.MinEffortProblem(m, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, 9)
        return lie_opt.solve(p, gtol=1e-12, atol=1e-9, throw=False).cost

    fd = (built_inside(1.0 + H) - built_inside(1.0 - H)) / (2 * H)
    assert_close(jax.grad(built_inside)(1.0), fd, "implicit_vs_resolve_fd", "traced model")
    closed = lie_opt.load_mjcf(four_bar_xml())
    with pytest.raises(ValueError, match="with_model"):
        jax.grad(lambda s: lie_opt.MinEffortProblem(
            closed.replace(home=closed.home * s), [0.0], [0.6], 1.0, 7).cost(jnp.zeros(1)))(1.0)
