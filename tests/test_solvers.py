"""Tests for lie_opt.optimize (solvers.py): the modified Newton direction, the BFGS update and
the backtracking line search as functions; Newton, BFGS and steepest descent on the paper's
two-link lift (convergence rates, monotone decrease, statuses, errors); results and their
sampled torques against scipy's B-splines and MuJoCo; batches against solo solves, sharding
over simulated devices, a solve compiled with XLA's default optimisation level; derivatives of
solves (implicit differentiation) against finite differences of re-solves; multistart."""

import json
import os
import subprocess
import sys
import textwrap

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from scipy.interpolate import BSpline

import lie_opt
from lie_opt.models.generators import four_bar_xml
from lie_opt._src.solvers import backtrack, bfgs_update, modified_newton_direction
from lie_opt.optimize import SolveError, Status
from tolerances import TOL, assert_close

PI = np.pi


@pytest.fixture(scope="module")
def steepest_229(lift):
    return lie_opt.solve(lift, "steepest_descent", max_iter=229, throw=False)


def _run_history(result, field):
    """history.FIELD over iterations 0 .. result.iterations (the entries written)."""
    k = int(result.iterations)
    return np.asarray(getattr(result.history, field))[: k + 1]


# ------------------------------------------------------------------ the modified Newton direction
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


@pytest.mark.parametrize("eps", [1e-10, 1e-4])
def test_modified_newton_direction_reflects_and_floors_the_eigenvalues(eps):
    """d = -Q diag(1 / max(|lam|, eps max|lam|)) Q^T g on H = Q diag(lam) Q^T built with chosen
    eigenvalues: the largest in magnitude negative, a negative and a positive one below the
    floor (eps = 1e-4: floor 0.05), a tiny one and ordinary positive ones."""
    rng = np.random.default_rng(7)
    lam = np.array([-500.0, -7.0, -1e-3, 1e-14, 2.0, 0.02, 300.0])
    Q, _ = np.linalg.qr(rng.normal(size=(lam.size, lam.size)))
    H = Q @ np.diag(lam) @ Q.T
    H = 0.5 * (H + H.T)
    g = rng.normal(size=lam.size)
    floor = eps * np.max(np.abs(lam))
    want = -Q @ ((Q.T @ g) / np.maximum(np.abs(lam), floor))
    got = np.asarray(jax.jit(modified_newton_direction, static_argnums=2)(H, g, eps))
    assert_close(got, want, "newton_direction", f"modified Newton direction, eps = {eps}")
    assert g @ got < 0


# ------------------------------------------------------------------ the BFGS update
def _bfgs_reference(H0, s, y):
    rho = 1.0 / (s @ y)
    V = np.eye(s.size) - rho * np.outer(s, y)
    return V @ H0 @ V.T + rho * np.outer(s, s)


def test_bfgs_update_satisfies_the_secant_condition_and_scales_the_first_step():
    """H_new y = s; the first update starts from (s.y / y.y) I whatever Hinv is, later ones from
    Hinv; the update of an SPD Hinv with s.y > 0 is SPD; without curvature (s.y <= 0) a later
    update leaves Hinv as it is."""
    rng = np.random.default_rng(3)
    P = 5
    A = rng.normal(size=(P, P))
    Hinv = A @ A.T + 0.5 * np.eye(P)
    s = rng.normal(size=P)
    y = rng.normal(size=P)
    y = y if s @ y > 0 else -y
    update = jax.jit(bfgs_update)
    for first in (True, False):
        H_new = np.asarray(update(Hinv, s, y, jnp.asarray(first)))
        assert_close(H_new @ y, s, "bfgs_update", f"secant condition, first={first}")
        H0 = (s @ y) / (y @ y) * np.eye(P) if first else Hinv
        assert_close(H_new, _bfgs_reference(H0, s, y), "bfgs_update", f"update, first={first}")
        assert np.linalg.eigvalsh(0.5 * (H_new + H_new.T))[0] > 0
    skipped = np.asarray(update(Hinv, s, -y, jnp.asarray(False)))
    np.testing.assert_array_equal(skipped, Hinv)


def test_bfgs_update_keeps_the_inverse_hessian_positive_definite():
    s, y = jnp.array([1.0, 0.0]), jnp.array([-1.0, 0.5])  # s.y = -1: no curvature
    for first in (True, False):
        H = np.asarray(jax.jit(bfgs_update)(jnp.eye(2), s, y, jnp.asarray(first)))
        assert np.linalg.eigvalsh(H)[0] > 0, f"first={first}: {H}"


# ------------------------------------------------------------------ the line search
def test_line_search_reports_failure_when_no_decrease_exists():
    f = lambda x: jnp.sum(x**2)
    x = jnp.array([1.0, -2.0])
    ascent = 2 * x  # the gradient itself: f increases for every step size
    a, _, ok = backtrack(f, x, f(x), -jnp.sum(ascent * ascent), ascent, jnp.array(1.0), 30)
    assert not bool(ok)


def test_a_stopped_member_takes_no_line_search_trials_in_a_vmapped_batch():
    """Two members under vmap: one active with a step accepted at the first trial, one stopped
    whose every trial would fail (NaN cost, as after a NaN start). The batch's loop takes one
    trial, not max_steps: the stopped member neither runs nor prolongs it."""
    trials = []

    def f(x):
        jax.debug.callback(lambda: trials.append(1))  # once per trial of the batched loop
        return jnp.sum(x**2)

    x = jnp.array([[1.0, -2.0], [jnp.nan, 0.0]])
    d = -x
    J = jnp.sum(x**2, -1)
    slope = -jnp.sum(x * x, -1)
    run = jax.jit(jax.vmap(lambda x, J, s, d, act: backtrack(f, x, J, s, d, jnp.array(1.0), 30, active=act)))
    a, Ja, ok = run(x, J, slope, d, jnp.array([True, False]))
    jax.effects_barrier()
    assert len(trials) == 1
    assert bool(ok[0]) and bool(ok[1]) and float(a[1]) == 1.0
    assert float(Ja[0]) == 0.0 and np.isnan(float(Ja[1]))  # the stopped member's J, untouched
    trials.clear()
    run(x, J, slope, d, jnp.array([True, True]))
    jax.effects_barrier()
    assert len(trials) == 30  # the NaN member, active, runs out the trials


def test_a_stopped_member_costs_a_bfgs_batch_no_evaluations(two_link):
    """BFGS batches: a member that stopped at once (a NaN start) adds no cost evaluation to the
    batch (optax's zoom search included): the batch (a, b, a) and the batch (a, b, NaN start)
    evaluate the cost equally often (counted by a zero cost term's debug callback, once per
    batched evaluation), and a and b end the same."""
    calls = []

    def counter(t, q, qd, qdd, tau):
        jax.debug.callback(lambda: calls.append(1))
        return 0.0 * t

    p = lie_opt.MinEffortProblem(two_link, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, terms=(counter,))
    goals = np.array([[PI / 2, 0.0], [1.0, -0.5], [PI / 2, 0.0]])
    runs = []
    for third in ([-PI / 2, 0.0], [np.nan, 0.0]):
        starts = np.array([[-PI / 2, 0.0], [0.3, 0.1], third])
        calls.clear()
        r = lie_opt.solve_batch(p, starts, goals, method="bfgs")
        jax.effects_barrier()
        runs.append((len(calls), r))
    (n_copy, copy), (n_nan, nan) = runs
    assert [int(s) for s in nan.status] == [0, 0, int(Status.NON_FINITE)]
    assert n_nan == n_copy, (n_nan, n_copy)
    np.testing.assert_array_equal(np.asarray(nan.params)[:2], np.asarray(copy.params)[:2])


def test_a_bfgs_pool_gives_every_member_its_own_solve(lift):
    """BFGS in a pool of 2 slots for 7 members (one with a NaN start): the vmapped batch's
    statuses and iteration counts, its parameters to rounding. A member that takes over a slot
    starts from its own state (identity inverse Hessian, fresh zoom line search), not from the
    state its slot's last member left."""
    rng = np.random.default_rng(9)
    starts, goals = rng.uniform(-2, 2, (2, 7, 2))
    starts[3] = np.nan
    kw = dict(method="bfgs", max_iter=80)
    batch = lie_opt.solve_batch(lift, starts, goals, slots=None, **kw)
    pool = lie_opt.solve_batch(lift, starts, goals, slots=2, **kw)
    np.testing.assert_array_equal(np.asarray(pool.status), np.asarray(batch.status))
    np.testing.assert_array_equal(np.asarray(pool.iterations), np.asarray(batch.iterations))
    assert int(batch.status[3]) == int(Status.NON_FINITE)
    assert np.sum(np.asarray(batch.status) == Status.CONVERGED) >= 5
    ok = np.isfinite(np.asarray(batch.cost))
    assert_close(np.asarray(pool.params)[ok], np.asarray(batch.params)[ok], "batch_vs_solo",
                 "BFGS pool vs vmapped parameters")


# ------------------------------------------------------------------ statuses at the edges
def test_problem_started_at_its_optimum_converges_at_iteration_zero(lift, newton_solution):
    again = lie_opt.solve(lift, init=newton_solution.params)
    assert again.converged and int(again.iterations) == 0


def test_a_problem_without_free_parameters_is_its_trajectorys_cost(two_link):
    """Six control points fix the whole spline (three by each boundary): Newton alone and a
    (vmapped) BFGS multistart return it at iteration 0, converged, with the problem's own cost
    there; the gradient of that cost in the duration matches its finite difference."""
    p = lie_opt.MinEffortProblem(two_link, start=[-PI / 2, 0.0], goal=[PI / 2, 0.0], duration=1.0,
                                 num_control_points=6)
    assert p.num_params == 0
    empty = jnp.zeros(0)
    J = float(p.cost(empty))
    r = lie_opt.solve(p, "newton")
    assert r.converged and int(r.iterations) == 0 and r.params.shape == (0,)
    assert_close(r.cost, J, "batch_vs_solo_cost", "newton")
    best, members = lie_opt.solve_multistart(p, 3, method="bfgs")
    assert np.all(np.asarray(members.status) == Status.CONVERGED)
    assert np.all(np.asarray(members.iterations) == 0)
    assert_close(best.cost, J, "batch_vs_solo_cost", "multistart")
    dJ = jax.grad(lambda T: lie_opt.solve(p.with_boundary(duration=T)).cost)(1.0)
    h = 1e-6
    fd = (float(p.with_boundary(duration=1.0 + h).cost(empty))
          - float(p.with_boundary(duration=1.0 - h).cost(empty))) / (2 * h)
    assert_close(dJ, fd, "implicit_vs_resolve_fd", "dJ/dT")


def test_solver_options_are_checked_naming_the_argument(lift):
    """Every option of solve, solve_batch and solve_multistart that is not usable is refused,
    naming it (no silent truncation of 7.5 iterations, no run to max_iter on a negative
    tolerance), before anything compiles."""
    pair = (np.zeros((2, 2)), np.ones((2, 2)))
    for kwargs, message in [
        (dict(gtol=-1.0), "gtol: expected a finite number >= 0"),
        (dict(gtol=np.nan), "gtol"), (dict(gtol="a"), "gtol"), (dict(gtol=[1e-8, 1e-8]), "gtol"),
        (dict(gtol="1e-8"), "gtol"), (dict(gtol=True), "gtol"),
        (dict(atol=-1.0), "atol"), (dict(max_iter=7.5), "max_iter: expected an int >= 1"),
        (dict(max_iter=None), "max_iter"), (dict(max_iter=True), "max_iter"),
        (dict(max_linesearch_steps=0), "max_linesearch_steps: expected an int >= 1"),
        (dict(max_linesearch_steps=1.5), "max_linesearch_steps"),
    ]:
        for call in (lambda: lie_opt.solve(lift, **kwargs), lambda: lie_opt.solve_batch(lift, *pair, **kwargs),
                     lambda: lie_opt.solve_multistart(lift, 2, **kwargs)):
            with pytest.raises(ValueError, match=message):
                call()
    for kwargs, message in [(dict(num_starts=2.7), "num_starts"), (dict(seed=-1), "seed: expected an int >= 0"),
                            (dict(seed=1.5), "seed"), (dict(spread=np.inf), "spread: expected a finite")]:
        with pytest.raises(ValueError, match=message):
            lie_opt.solve_multistart(lift, **{"num_starts": 2, **kwargs})
    for init in (np.zeros(lift.num_params, complex), [[0.0], [0.0, 1.0]], "abcd"):
        with pytest.raises(ValueError, match="init: expected real numbers"):
            lie_opt.solve(lift, init=init)
    with pytest.raises(ValueError, match="max_iter: expected a static int"):
        jax.jit(lambda k: lie_opt.solve(lift, max_iter=k).cost)(20)


def test_a_guess_of_another_dtype_is_taken_in_the_problems(lift, newton_solution):
    """A float32 or integer initial guess solves as the problem's float64 guess would."""
    guess = np.asarray(lift.initial_guess())
    for init in (guess.astype(np.float32), np.round(guess).astype(int), guess.tolist()):
        r = lie_opt.solve(lift, init=init)
        assert r.params.dtype == newton_solution.params.dtype and r.converged
        assert_close(r.cost, newton_solution.cost, "optimum_analytic_vs_autodiff", type(init).__name__)


def test_members_and_sample_times_out_of_range_are_refused(lift, newton_solution):
    """A batch member index past the batch, or a time outside [0, T], is an error naming it,
    not a clamped answer; T itself (and 0) are inside; ``hold`` holds the end past T."""
    batch = lie_opt.solve_batch(lift, np.zeros((2, 2)), np.ones((2, 2)), max_iter=3)
    assert float(batch.member(-1).cost) == float(batch.cost[1])
    for i in (2, -3, 1.5, True):
        with pytest.raises(ValueError, match=r"i: expected a member index in \[-2, 2\)"):
            batch.member(i)
    T = newton_solution.duration()
    assert newton_solution.sample(t=[0.0, T])["q"].shape == (2, 2)
    for t in ([0.5, 5.0], [-0.1], [np.nan]):
        with pytest.raises(ValueError, match=r"t: expected times in \[0, T\]"):
            newton_solution.sample(t=t)
    held = lift.sample(newton_solution.params, [T, 2 * T], hold=True)["q"]
    np.testing.assert_array_equal(held[1], held[0])
    for t in ([-0.1], [np.nan]):
        with pytest.raises(ValueError, match="t: expected finite times >= 0"):
            lift.sample(newton_solution.params, t, hold=True)


def test_nan_start_is_refused_eagerly_and_reported_under_jit(lift):
    p = lift
    with pytest.raises(ValueError, match="start: contains NaN"):
        p.with_boundary(start=jnp.array([jnp.nan, 0.0]))
    solve = jax.jit(lambda s: lie_opt.solve(p.with_boundary(start=s), throw=False))
    r = solve(jnp.array([jnp.nan, 0.0]))
    assert int(r.status) == Status.NON_FINITE


def test_throw_raises_a_readable_error(lift):
    with pytest.raises(SolveError, match="max_iter"):
        lie_opt.solve(lift, "steepest_descent", max_iter=3)
    with pytest.raises(ValueError, match="method"):
        lie_opt.solve(lift, "gradient_ascent")
    with pytest.raises(ValueError, match="matmul_precision"):
        lie_opt.solve(lift, matmul_precision="fp8")


# ------------------------------------------------------------------ the two-link lift
def test_newton_converges_like_the_paper(lift, newton_solution):
    r = newton_solution
    assert r.converged, r.message()
    assert r.grad_norm <= 1e-8 * r.cost
    assert 5 <= int(r.iterations) <= 25  # the paper reports 13
    _, g, H = jax.jit(lift.cost_grad_hessian)(r.params)
    assert np.linalg.norm(g) <= 1e-8 * r.cost
    assert np.linalg.eigvalsh(np.asarray(H))[0] > 0  # a strict local minimum


def test_newton_converges_quadratically_near_the_optimum(newton_solution):
    """|g_{k+1}| <= C |g_k|^2 over the last three iterations (C = TOL["newton_quadratic"]), and
    the cost never increases (beyond the line search's few-ulp slack)."""
    g = _run_history(newton_solution, "grad_norm")
    cost = _run_history(newton_solution, "cost")
    assert g.size >= 4 and np.all(np.isfinite(g))
    ratios = g[-3:] / g[-4:-1] ** 2
    assert np.all(ratios <= TOL["newton_quadratic"]), f"g_(k+1) / g_k^2 = {ratios}, |g| = {g}"
    assert np.all(np.diff(cost) <= 16 * np.finfo(float).eps * cost[:-1]), cost


def test_steepest_descent_is_far_from_converged_after_229_iterations(steepest_229, newton_solution):
    r = steepest_229
    assert int(r.status) == Status.MAX_ITERATIONS
    assert r.cost > newton_solution.cost * (1 + 1e-3)
    assert r.grad_norm > 1e3 * newton_solution.grad_norm


def test_steepest_descent_decreases_the_cost_monotonically(steepest_229):
    """Every accepted step lowers the cost and moves theta, and 229 iterations reach less than
    half the initial cost (2628 -> ~640): a solver that does not move fails here."""
    cost = _run_history(steepest_229, "cost")
    steps = _run_history(steepest_229, "step")
    assert cost.size == 230
    assert np.all(np.diff(cost) < 0), np.max(np.diff(cost))
    assert np.all(steps[1:] > 0)
    assert cost[-1] < 0.5 * cost[0], (cost[0], cost[-1])
    assert float(steepest_229.cost) == pytest.approx(cost[-1], rel=1e-15)


def test_bfgs_reaches_the_newton_optimum_in_more_iterations(lift, newton_solution):
    """The paper: BFGS gets close fast but needs many more iterations than Newton to finish.
    Its last step is one the zoom line search misses (|grad| 2.4e-5, strong-Wolfe point not
    found in max_ls steps); the Armijo fallback takes it, so it converges. The cost never
    increases (beyond the few-ulp slack of the line searches)."""
    r = lie_opt.solve(lift, "bfgs", max_iter=400, throw=False)
    assert int(r.status) == Status.CONVERGED, r.message()
    assert float(r.cost) == pytest.approx(float(newton_solution.cost), rel=1e-9)
    assert int(r.iterations) > 2 * int(newton_solution.iterations)
    cost = _run_history(r, "cost")
    assert np.all(np.diff(cost) <= 16 * np.finfo(float).eps * cost[:-1]), cost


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


# ------------------------------------------------------------------ results
def test_result_samples_the_trajectory(lift, newton_solution, two_link_xml):
    """Result.sample: boundary values, and the states and torques against independent oracles:
    scipy's BSpline of the solution's control points (q, dq/dt, d2q/dt2) and MuJoCo's
    mj_inverse on those states."""
    s = newton_solution.sample(num=11)
    assert s["q"].shape == (11, 2) and s["tau"].shape == (11, 2)
    assert_close(s["q"][0], [-PI / 2, 0], "lie_identity", "start")
    assert_close(s["q"][-1], [PI / 2, 0], "lie_identity", "goal")
    assert_close(s["tau"], jax.vmap(lambda *x: lie_opt.inverse_dynamics(lift.dynamics.model, *x))(
        s["q"], s["qd"], s["qdd"]), "lie_identity", "torques")

    p, T = newton_solution.problem, newton_solution.duration()
    assert_close(s["t"], np.linspace(0.0, T, 11), "lie_identity", "sample times")
    curve = BSpline(np.asarray(p.spline.knots), np.asarray(p.control_points(newton_solution.params)),
                    p.spline.degree)
    u = s["t"] / T
    ref = [curve(u), curve.derivative(1)(u) / T, curve.derivative(2)(u) / T**2]
    for key, want in zip(("q", "qd", "qdd"), ref):
        assert_close(s[key], want, "spline_basis", f"sampled {key} vs scipy BSpline")
    mj = mujoco.MjModel.from_xml_path(two_link_xml)
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d = mujoco.MjData(mj)
    tau = np.empty_like(s["tau"])
    for k in range(len(u)):
        d.qpos[:], d.qvel[:], d.qacc[:] = ref[0][k], ref[1][k], ref[2][k]
        mujoco.mj_inverse(mj, d)
        tau[k] = d.qfrc_inverse
    assert_close(s["tau"], tau, "id_vs_mujoco", "sampled torques vs mj_inverse")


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
    """The default batch (on a CPU, a pool of 16 slots) against solo solves; the vmapped batch and
    pools are compared in _assert_pool_equals_batch."""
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
        assert_close(res.cost[i] / solo.cost, 1.0, "batch_vs_solo_cost", f"member {i}: cost")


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
        assert_close(res.cost[i] / solo.cost, 1.0, "batch_vs_solo_cost", f"member {i}: cost")


def test_bad_members_do_not_spoil_a_batch(lift):
    """10% of 256 members get NaN starts, far-away goals (which exhaust the iteration budget or
    fail otherwise) or a negative duration; every other member's result is bit-for-bit the clean
    batch's."""
    rng = np.random.default_rng(6)
    B = 256
    starts = rng.uniform(-PI, PI, (B, 2))
    goals = rng.uniform(-PI, PI, (B, 2))
    clean = lie_opt.solve_batch(lift, starts, goals, max_iter=30, slots=None)
    bad = rng.choice(B, B // 10, replace=False)
    starts_bad, goals_bad = starts.copy(), goals.copy()
    durations = np.full(B, float(lift.duration))
    starts_bad[bad[::3]] = np.nan
    goals_bad[bad[1::3]] = 1e4
    durations[bad[2::3]] = -1.0
    dirty = lie_opt.solve_batch(lift, starts_bad, goals_bad, durations, max_iter=30, slots=None)
    st = np.asarray(dirty.status)
    assert np.all(st[bad[::3]] == Status.NON_FINITE)
    assert np.all(np.isfinite(np.asarray(dirty.cost)[bad[1::3]]))
    assert np.all(st[bad[2::3]] == Status.INVALID_INPUT)
    assert np.all(np.isnan(np.asarray(dirty.cost)[bad[2::3]]))
    good = np.setdiff1d(np.arange(B), bad)
    np.testing.assert_array_equal(np.asarray(dirty.params)[good], np.asarray(clean.params)[good])
    np.testing.assert_array_equal(st[good], np.asarray(clean.status)[good])
    np.testing.assert_array_equal(np.asarray(dirty.iterations)[good],
                                  np.asarray(clean.iterations)[good])
    # The far goals' solves (costs ~1e16, gradients ~1e7) amplify the two programs' rounding
    # differences along their iterations: their values are compared at their own tolerances.
    _assert_pool_equals_batch(lift, starts_bad, goals_bad, durations, dirty, max_iter=30,
                              far=np.isin(np.arange(B), bad[1::3]))


def test_the_default_on_a_cpu_is_a_pool_of_16_slots(lift):
    """slots="auto" (the default) on a CPU runs a batch of 64 members or more as the program of
    slots=16, a smaller one as the vmapped program; the CPU is the default device here either
    as a platform name or as a device (jax.default_device)."""
    def program(B, **kw):
        solve = lambda s, g: lie_opt.solve_batch(lift, s, g, max_iter=3, **kw).cost
        return str(jax.make_jaxpr(solve)(np.zeros((B, 2)), np.ones((B, 2))))

    with jax.default_device("cpu"):
        default = program(64)
        assert default == program(64, slots=16)
        assert default != program(64, slots=None)
    with jax.default_device(jax.devices("cpu")[0]):
        assert program(63) == program(63, slots=None)


def _assert_pool_equals_batch(problem, starts, goals, durations, batch, max_iter, far):
    """A pool of 23 slots (B = 256 is no multiple of it) gives every member its own solve: the
    vmapped batch's status and iteration count exactly, its parameters, cost and history to
    rounding (both sides' matrices are batched differently), in the caller's order; the members
    ``far`` selects (ill-conditioned ones) to their own looser tolerances."""
    pool = lie_opt.solve_batch(problem, starts, goals, durations, max_iter=max_iter, slots=23)
    np.testing.assert_array_equal(np.asarray(pool.status), np.asarray(batch.status))
    np.testing.assert_array_equal(np.asarray(pool.iterations), np.asarray(batch.iterations))
    finite = np.isfinite(np.asarray(batch.cost))
    for k in far.nonzero()[0][finite[far]]:
        assert_close(np.asarray(pool.params)[k], np.asarray(batch.params)[k], "batch_vs_solo_far",
                     f"pooled vs vmapped parameters, far member {k}")
        assert_close(np.asarray(pool.cost)[k] / np.asarray(batch.cost)[k], 1.0,
                     "batch_vs_solo_far_cost", f"pooled vs vmapped cost, far member {k}")
    ok = finite & ~far
    assert_close(np.asarray(pool.params)[ok], np.asarray(batch.params)[ok], "batch_vs_solo",
                 "pooled vs vmapped parameters")
    assert_close(np.asarray(pool.cost)[ok] / np.asarray(batch.cost)[ok], np.ones(ok.sum()), "batch_vs_solo_cost",
                 "pooled vs vmapped cost")
    np.testing.assert_array_equal(np.isnan(np.asarray(pool.grad_norm)), np.isnan(np.asarray(batch.grad_norm)))
    for field in ("cost", "grad_norm", "step"):
        got, want = (np.asarray(getattr(r.history, field)) for r in (pool, batch))
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))  # every member, failed ones too
        got, want = got[ok], want[ok]
        scale = np.nanmax(np.abs(want), axis=1, keepdims=True)
        assert_close(np.nan_to_num(got) / scale, np.nan_to_num(want) / scale, "batch_vs_solo",
                     f"pooled vs vmapped history.{field}")
    assert_close(np.asarray(pool.problem.goal), np.asarray(batch.problem.goal), "lie_identity",
                 "each member's own problem")


# ------------------------------------------------------------------ fresh processes
def _python(script: str, xla_flags: str) -> subprocess.CompletedProcess:
    """Run ``script`` in a fresh interpreter (the same lie_opt: PYTHONPATH and cwd are
    inherited) with float64 on and XLA_FLAGS replaced."""
    env = dict(os.environ, JAX_ENABLE_X64="1", LIE_OPT_NO_CACHE="1", XLA_FLAGS=xla_flags)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=600, env=env)


SHARDING_SCRIPT = textwrap.dedent(
    """
    import jax
    import jax.numpy as jnp
    import numpy as np
    from importlib import resources
    import lie_opt
    from jax.sharding import Mesh

    assert jnp.zeros(1).dtype == jnp.float64
    assert len(jax.devices()) == 4, jax.devices()
    model = lie_opt.load_mjcf(str(resources.files("lie_opt.models") / "two_link.xml"))
    p = lie_opt.MinEffortProblem(model, [-1.0, 0.0], [1.0, 0.0], 1.0)
    rng = np.random.default_rng(0)
    B = 38  # not a multiple of 4: exercises the padding
    starts, goals = rng.uniform(-3, 3, (2, B, 2))
    starts[5] = np.nan  # a failed member stays failed, in its place
    ref = lie_opt.solve_batch(p, starts, goals, max_iter=40, slots=None)  # vmapped
    mesh2 = Mesh(np.array(jax.devices()[:2]), ("b",))
    for devices in ("all", mesh2):
        sh = lie_opt.solve_batch(p, starts, goals, max_iter=40, devices=devices, slots=None)
        assert sh.params.shape == ref.params.shape
        np.testing.assert_array_equal(np.asarray(sh.status), np.asarray(ref.status))
        np.testing.assert_allclose(np.asarray(sh.params), np.asarray(ref.params), rtol=1e-9, atol=1e-9)
        # Iteration counts may differ by a step where |grad| lands on the tolerance within
        # rounding (per-device kernels sum in another order); costs agree to rounding.
        np.testing.assert_allclose(np.asarray(sh.cost), np.asarray(ref.cost), rtol=1e-12)
        assert sh.sample(num=3, i=7)["q"].shape == (3, 2)
    # a pool of 3 slots on each device (10 members each)
    pool = lie_opt.solve_batch(p, starts, goals, max_iter=40, devices="all", slots=3)
    np.testing.assert_array_equal(np.asarray(pool.status), np.asarray(ref.status))
    np.testing.assert_allclose(np.asarray(pool.params), np.asarray(ref.params), rtol=1e-9, atol=1e-9)
    assert int(ref.status[5]) == int(lie_opt.Status.NON_FINITE)

    # slots="auto" counts each device's share: 130 members are 65 a device on two devices (a
    # pool of 16 slots each), 33 a device on four (vmapped)
    def program(devices, **kw):
        solve = lambda s, g: lie_opt.solve_batch(p, s, g, max_iter=3, devices=devices, **kw).cost
        return str(jax.make_jaxpr(solve)(np.zeros((130, 2)), np.ones((130, 2))))

    assert program(mesh2) == program(mesh2, slots=16)
    assert program("all") == program("all", slots=None)
    print("SHARDED_OK")
    """
)


def test_sharded_batch_equals_unsharded_on_four_cpu_devices():
    """solve_batch on 4 CPU devices simulated in a fresh process: the sharded batch (padded to a
    multiple of 4) equals the unsharded one, in the caller's order, vmapped and in pools; the
    default slots follow each device's share of the batch. The process keeps the suite's
    compiler flags (conftest.py)."""
    flags = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    out = _python(SHARDING_SCRIPT, flags.strip())
    assert out.returncode == 0 and "SHARDED_OK" in out.stdout, out.stderr[-3000:]


DEFAULT_OPT_SCRIPT = textwrap.dedent(
    """
    import json
    import os
    import jax.numpy as jnp
    import numpy as np
    import lie_opt

    assert "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", "")
    assert "xla_disable_hlo_passes" not in os.environ.get("XLA_FLAGS", "")
    assert jnp.zeros(1).dtype == jnp.float64
    p = lie_opt.MinEffortProblem(lie_opt.models.two_link(), [-np.pi / 2, 0.0], [np.pi / 2, 0.0], 1.0)
    r = lie_opt.solve(p, "newton", throw=False)
    print(json.dumps(dict(status=int(r.status), iterations=int(r.iterations), cost=float(r.cost),
                          params=np.asarray(r.params).tolist())))
    """
)


def test_solve_with_default_xla_optimization(newton_solution):
    """The suite compiles at XLA's optimisation level 0 without two while-loop passes
    (conftest.py); users get XLA's defaults.
    A Newton solve of the lift compiled with the default options, in a fresh process, converges
    to the optimum found here, in the same number of iterations."""
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split()
                     if "xla_backend_optimization_level" not in f
                     and "xla_cpu_use_fusion_emitters" not in f
                     and "xla_disable_hlo_passes" not in f)
    out = _python(DEFAULT_OPT_SCRIPT, flags)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["status"] == Status.CONVERGED
    assert got["iterations"] == int(newton_solution.iterations)
    assert got["cost"] == pytest.approx(float(newton_solution.cost), rel=1e-12)
    assert_close(got["params"], newton_solution.params, "xla_opt_level", "default vs level 0")


# ------------------------------------------------------------------ derivatives of solves
# Implicit differentiation at the optimum against central differences of re-solves.
FD_H = 1e-5  # central differences of re-solves


def _central(f, x):
    x = np.asarray(x, dtype=float)
    return np.stack([(f(x + FD_H * e) - f(x - FD_H * e)) / (2 * FD_H) for e in np.eye(x.size)], -1)


def _grad_and_resolve_fd(f, x):
    """jax.grad of a scalar f at x, and central differences of f's values from re-solves; both
    from one compiled value_and_grad program (the values are its primal outputs)."""
    vg = jax.jit(jax.value_and_grad(f))
    return np.asarray(vg(x)[1]), _central(lambda p: vg(p)[0], x)


def test_grad_of_the_optimal_effort_matches_finite_differences_of_re_solves(two_link, lift):
    """p = (goal (2,), duration, mass scale of link 2, length of link 1): grad J*(p)."""
    model, problem = two_link, lift

    def optimal_effort(p):
        m = model.replace(inertias=model.inertias.at[1].multiply(p[3]),
                          home=model.home.at[1, 0, 3].set(p[4]))
        pr = problem.with_model(m).with_boundary(goal=p[:2], duration=p[2])
        return lie_opt.solve(pr, "newton", gtol=1e-12, atol=1e-9, throw=False).cost

    p0 = np.array([PI / 2, 0.0, 1.0, 1.0, float(model.home[1, 0, 3])])
    grad, fd = _grad_and_resolve_fd(optimal_effort, p0)
    assert_close(grad, fd, "implicit_vs_resolve_fd", "grad of the optimal effort")
    assert np.all(np.abs(grad) > 1.0)  # every parameter matters here: not a vacuous match


def test_jacobian_and_jvp_of_the_optimal_parameters(lift):
    problem = lift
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
    grad, fd = _grad_and_resolve_fd(optimal_effort, p0)
    assert_close(grad, fd, "implicit_vs_resolve_fd", "closed chain: goal and crank length")


def test_grad_through_solve_batch_is_per_member_and_nan_where_not_converged(lift):
    """The Jacobian of a batch's optimal efforts in the goals (reverse mode: one cotangent per
    member, the others zero) is block diagonal, its blocks are the members' solo gradients; a
    member that failed (a NaN start: NON_FINITE) gets NaN in its own column and leaves the
    others' gradients finite; a solve stopped with a finite cost (MAX_ITERATIONS) gets a NaN
    gradient too (reverse mode, where a select would give zeros). Through a pool of two slots for the three members, the
    derivative along a random direction of the goals (forward mode) is those blocks applied to
    it, NaN for the failed member."""
    problem = lift
    rng = np.random.default_rng(4)
    starts = rng.uniform(-1, 1, (3, 2))
    starts[2, 0] = np.nan
    goals = rng.uniform(-1, 1, (3, 2))
    kw = dict(gtol=1e-12, atol=1e-9)

    def costs(g, slots=None):
        r = lie_opt.solve_batch(problem, starts, g, slots=slots, **kw)
        return r.cost, r.status

    per_member, status = jax.jit(jax.jacobian(costs, has_aux=True))(goals)  # (3, 3, 2), (3,)
    assert [int(s) for s in status] == [0, 0, int(lie_opt.Status.NON_FINITE)]
    per_member = np.asarray(per_member)
    solo = jax.jit(jax.grad(lambda s, g: lie_opt.solve(
        problem.with_boundary(start=s, goal=g), throw=False, **kw).cost, argnums=1))
    for i in range(2):
        assert_close(per_member[i, i], solo(starts[i], goals[i]), "batch_vs_solo", f"member {i}")
        assert np.all(per_member[i, 1 - i] == 0.0)  # a member's effort ignores the others' goals
        assert np.all(np.abs(per_member[i, i]) > 1.0)
    assert np.all(np.isnan(per_member[:, 2]))
    assert np.all(per_member[2, :2] == 0.0)

    def stopped_early(g):  # 2 iterations: MAX_ITERATIONS with a finite cost
        r = lie_opt.solve(problem.with_boundary(start=starts[0], goal=g), throw=False, max_iter=2)
        return r.cost, r.status

    (cost, st), grad = jax.jit(jax.value_and_grad(stopped_early, has_aux=True))(goals[0])
    assert int(st) == int(lie_opt.Status.MAX_ITERATIONS) and np.isfinite(float(cost))
    assert np.all(np.isnan(np.asarray(grad)))

    dg = rng.normal(size=goals.shape)
    (_, pool_status), (dcost, _) = jax.jit(lambda g, d: jax.jvp(lambda g: costs(g, slots=2), (g,), (d,)))(goals, dg)
    assert [int(s) for s in pool_status] == [0, 0, int(lie_opt.Status.NON_FINITE)]
    want = np.einsum("ik,ik->i", per_member[[0, 1], [0, 1]], dg[:2])
    assert_close(np.asarray(dcost)[:2], want, "batch_vs_solo", "pool: d(efforts) along dg")
    assert np.isnan(float(dcost[2]))


def test_grad_with_respect_to_the_whole_problem_and_a_traced_model(two_link):
    """jax.grad of the optimal effort with respect to the problem pytree itself (here: its
    weight W) matches re-solves; a tree problem can be built from a traced model; a closed
    chain asks for with_model instead."""
    model = two_link
    problem = lie_opt.MinEffortProblem(model, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, 9, weight=[1.0, 2.0])
    # one value_and_grad program gives the gradient and, as its values, the re-solves
    effort = jax.jit(jax.value_and_grad(lambda p: lie_opt.solve(p, gtol=1e-12, atol=1e-9, throw=False).cost))
    g = effort(problem)[1]
    assert isinstance(g, lie_opt.MinEffortProblem)
    w22 = lambda w: effort(problem.with_weight(np.diag([1.0, w])))[0]
    fd = (w22(2.0 + FD_H) - w22(2.0 - FD_H)) / (2 * FD_H)
    assert_close(g.weight[1, 1], fd, "implicit_vs_resolve_fd", "d J* / d W_22")

    def built_inside(s):
        m = model.replace(inertias=model.inertias * s[0])
        p = lie_opt.MinEffortProblem(m, [-PI / 2, 0.0], [PI / 2, 0.0], 1.0, 9)
        return lie_opt.solve(p, gtol=1e-12, atol=1e-9, throw=False).cost

    grad, fd = _grad_and_resolve_fd(built_inside, np.array([1.0]))
    assert_close(grad, fd, "implicit_vs_resolve_fd", "traced model")
    closed = lie_opt.load_mjcf(four_bar_xml())
    with pytest.raises(ValueError, match="with_model"):
        jax.grad(lambda s: lie_opt.MinEffortProblem(
            closed.replace(home=closed.home * s), [0.0], [0.6], 1.0, 7).cost(jnp.zeros(1)))(1.0)


# ------------------------------------------------------------------ many seeds
def test_multistart_finds_the_lower_branch_of_the_lift(lift):
    best, members = lie_opt.solve_multistart(lift, num_starts=8, seed=0)
    single = lie_opt.solve(lift)
    assert members.cost.shape == (8,)
    assert_close(members.params[0], single.params, "batch_vs_solo", "member 0 = the plain solve")
    converged = np.asarray(members.converged)
    costs = np.asarray(members.cost)
    assert float(best.cost) == costs[converged].min() and bool(best.converged)
    # The straight-line guess leads to one branch (352.946); another has lower effort.
    assert float(best.cost) < float(single.cost) - 10.0
    again, _ = lie_opt.solve_multistart(lift, num_starts=8, seed=0)
    assert np.array_equal(np.asarray(again.params), np.asarray(best.params))


def test_multistart_guesses_are_seeded_and_scaled(lift):
    g0 = lie_opt.optimize.multistart_guesses(lift, 5, seed=3, spread=0.1)
    g1 = lie_opt.optimize.multistart_guesses(lift, 5, seed=3, spread=0.1)
    g2 = lie_opt.optimize.multistart_guesses(lift, 5, seed=4, spread=0.1)
    assert np.array_equal(g0, g1) and not np.array_equal(g0, g2)
    assert np.array_equal(g0[0], np.asarray(lift.initial_guess()))
    # No joint range on the lift: the scale is max(|goal - start|, 1) = pi for joint 1.
    dev = (g0[1:] - g0[0]).reshape(4, -1, 2)
    assert 0.05 * PI < np.std(dev[..., 0]) < 0.2 * PI and np.std(dev[..., 1]) < 0.2
    with pytest.raises(ValueError, match="num_starts"):
        lie_opt.solve_multistart(lift, num_starts=0)


def test_bad_durations_are_refused_eagerly_and_reported_per_member(lift):
    """A non-positive duration: ValueError naming it from the constructor and with_boundary; in
    a batch, INVALID_INPUT with a NaN cost for that member only, never a negative effort."""
    with pytest.raises(ValueError, match="duration"):
        lift.with_boundary(duration=-1.0)
    with pytest.raises(ValueError, match="duration"):
        lie_opt.MinEffortProblem(lift.dynamics.model, [0.0, 0.0], [1.0, 0.0], 0.0)
    starts = np.zeros((3, 2))
    goals = np.tile([1.0, 0.0], (3, 1))
    r = lie_opt.solve_batch(lift, starts, goals, durations=[1.0, -1.0, 0.0], max_iter=50)
    assert [int(s) for s in r.status] == [0, int(Status.INVALID_INPUT), int(Status.INVALID_INPUT)]
    assert np.isfinite(float(r.cost[0])) and np.all(np.isnan(np.asarray(r.cost[1:])))
    with pytest.raises(ValueError, match="starts"):
        lie_opt.solve_batch(lift, np.zeros((3, 5)), goals)
    for slots in (0, 2.5, True, "4"):
        with pytest.raises(ValueError, match="slots"):
            lie_opt.solve_batch(lift, starts, goals, slots=slots)
