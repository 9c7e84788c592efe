"""Tests for lie_opt.ClosedChainDynamics (closed_dynamics.py, closed_derivatives.py): the
dependent-joint solve and the differentiated constraints, actuator torques for exact and
redundant actuation against minimum-weighted-norm solutions computed here from the test's own
weights (KKT solve and least squares) and against virtual work, the torques' analytic first and
second derivatives against autodiff and finite differences, external wrenches, a MuJoCo replay
of the exactly actuated arm, closure statuses and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie_opt
from lie_opt import closed, models
from tolerances import TOL, assert_close

ROWER_KW = dict(independent=models.ROWER_INDEPENDENT, applied_torques={"oar_pivot": -40.0})


def _rower():
    """The rower with its walks as lax.scan, which compiles its 11 links faster (both walks give
    the same numbers: tests/test_derivatives.py and test_dynamics.py compare them)."""
    return models.rower().replace(tree_walk="scan")


def _states(rng, dyn, num, scale=0.3):
    na = dyn.num_coordinates
    ref = np.asarray(dyn.reference)[list(dyn.independent)]
    return (jnp.asarray(ref + scale * rng.uniform(-1, 1, (num, na))),
            jnp.asarray(rng.normal(size=(num, na))), jnp.asarray(rng.normal(size=(num, na))))


def _weighted_min_norm(W, SA, b):
    """argmin tau^T W tau subject to S_A^T tau = b, by a generic solve of the KKT system
    [[2 W, S_A], [S_A^T, 0]] [tau; mu] = [0; b]."""
    m, k = SA.shape
    K = np.block([[2 * W, SA], [SA.T, np.zeros((k, k))]])
    return np.linalg.solve(K, np.concatenate([np.zeros(m), b]))[:m]


# ------------------------------------------------------------------ the dependent solve
def _closure_checks(dyn):
    m, rows = dyn.model, dyn.idx_rows

    def one(qa, qda, qdda):
        q, qd, qdd, st = dyn.full_state(qa, qda, qdda)
        h = closed.closure_residual(m, q)[rows]
        J = closed.constraint_jacobian(m, q)[rows]
        # Jdot by autodiff (independent of the analytic Appendix formula used inside full_state)
        Jdot = jax.jvp(lambda q: closed.constraint_jacobian(m, q)[rows], (q,), (qd,))[1]
        Jh = jax.jacfwd(lambda q: closed.closure_residual(m, q)[rows])(q)
        return st, h, J @ qd, J @ qdd + Jdot @ qd, J - Jh

    return jax.jit(jax.vmap(one))


@pytest.mark.parametrize("name", ["four_bar", "closed_chain", "rower"])
def test_closure_solve_and_differentiated_constraints(name, four_bar):
    model, kw = {"four_bar": (four_bar, {}), "closed_chain": (models.closed_chain(), {}),
                 "rower": (_rower(), ROWER_KW)}[name]
    dyn = closed.ClosedChainDynamics(model, **kw)
    assert len(dyn.rows) == len(dyn.dependent)
    st, h, vel, acc, dJ = _closure_checks(dyn)(*_states(np.random.default_rng(1), dyn, 6))
    assert np.all(np.asarray(st) == 0)
    assert np.max(np.abs(h)) <= TOL["closure"], np.max(np.abs(h))
    assert np.max(np.abs(vel)) <= TOL["closure_derivative"], np.max(np.abs(vel))
    assert np.max(np.abs(acc)) <= TOL["closure_derivative"], np.max(np.abs(acc))
    # J (space-Jacobian construction) = dh/dq on the constraint manifold
    assert np.max(np.abs(dJ)) <= TOL["closure_derivative"], np.max(np.abs(dJ))


def test_continuation_keeps_the_assembly_branch_of_the_reference(four_bar):
    """Far from the reference (the crank turned by 3 rad), Newton started at the reference alone
    jumps to the four-bar's other assembly mode; the continuation stays on the reference's branch,
    the one that dense path tracking (400 steps along the segment) follows."""
    def solve(steps):
        dyn = closed.ClosedChainDynamics(four_bar, continuation_steps=steps, max_iter=100)
        qa = jnp.asarray(np.asarray(dyn.reference)[list(dyn.independent)] + 3.0)
        qp = jax.jit(dyn.dependent_positions)(qa)
        h = closed.closure_residual(four_bar, dyn.assemble(qa, qp))[dyn.idx_rows]
        assert np.max(np.abs(h)) <= TOL["closure"], (steps, np.max(np.abs(h)))  # a closed loop
        return np.asarray(qp)

    default, tracked, direct = solve(8), solve(400), solve(0)
    assert np.max(np.abs(default - tracked)) <= TOL["closure"], (default, tracked)
    assert np.max(np.abs(direct - tracked)) > 1.0, (direct, tracked)  # the other branch


# ------------------------------------------------------------------ torques
def test_redundant_virtual_work_and_minimum_norm(four_bar):
    """tau_red - tau_applied = E_A tau_A + J^T lambda (virtual work), S_A^T tau_A = b, and tau_A
    is the minimum-W-norm solution (against np.linalg.lstsq on the weighted system and a KKT
    solve, both with the test's W)."""
    model = four_bar.replace(actuated=(0, 1, 2))
    Wd = np.array([1.0, 2.5, 0.7])
    dyn = closed.ClosedChainDynamics(model, independent=("crank",), weight=Wd,
                                     applied_torques=[0.0, 0.4, -0.2])
    qa, qda, qdda = (s[0] for s in _states(np.random.default_rng(4), dyn, 1))

    @jax.jit
    def parts(qa, qda, qdda):
        q, qd, qdd, J, Jp, S = dyn.kinematics(qa, qda, qdda)
        r = lie_opt.inverse_dynamics(model, q, qd, qdd) - dyn.applied
        return r, S, J, dyn.torques(qa, qda, qdda), dyn.constraint_forces(qa, qda, qdda)

    r, S, J, tau, lam = (np.asarray(a) for a in parts(qa, qda, qdda))
    act = list(model.actuated)
    EA_tau = np.zeros(model.n)
    EA_tau[act] = tau
    assert_close(EA_tau + J.T @ lam, r, "virtual_work", "tau_red = E_A tau_A + J^T lambda")
    b = S.T @ r
    SA = S[act]
    assert_close(SA.T @ tau, b, "virtual_work", "S_A^T tau_A = b")
    # min |W^1/2 tau| s.t. S_A^T tau = b  <=>  min-norm y = W^1/2 tau of (S_A^T W^-1/2) y = b
    y, *_ = np.linalg.lstsq(SA.T / np.sqrt(Wd)[None, :], b, rcond=None)
    assert_close(tau, y / np.sqrt(Wd), "virtual_work", "minimum weighted norm vs lstsq")
    assert_close(tau, _weighted_min_norm(np.diag(Wd), SA, b), "virtual_work",
                 "minimum weighted norm vs KKT solve")
    assert np.max(np.abs(tau - _weighted_min_norm(np.eye(3), SA, b))) > 1e-3, "W must matter"


def _dependent_solves(fn, *args) -> int:
    """How many dependent-joint solves (the implicit function's custom_jvp) fn's program holds."""
    def count(jaxpr):
        k = 0
        for e in jaxpr.eqns:
            k += e.primitive.name == "custom_jvp_call"
            for v in e.params.values():
                for j in v if isinstance(v, (list, tuple)) else [v]:
                    if isinstance(j, jax.extend.core.ClosedJaxpr):
                        k += count(j.jaxpr)
                    elif isinstance(j, jax.extend.core.Jaxpr):
                        k += count(j)
        return k
    return count(jax.make_jaxpr(fn)(*args).jaxpr)


def test_torques_and_state_share_one_dependent_solve(arm, four_bar):
    """``torques_and_state`` (the samples of a motion) holds one dependent solve, not the two of
    ``torques`` and ``full_state`` called apart, and equals them at random states of the
    closed-chain arm: the torques P (tau_red - tau_applied) formed from ``kinematics`` here, the
    state ``full_state``'s. Where the rocker-driven four-bar cannot close, its torques are NaN and
    its status is full_state's."""
    dyn = closed.ClosedChainDynamics(arm)
    qa, qda, qdda = _states(np.random.default_rng(5), dyn, 3)
    assert _dependent_solves(dyn.torques_and_state, qa[0], qda[0], qdda[0]) == 1
    apart = lambda *x: (dyn.torques(*x), dyn.full_state(*x))
    assert _dependent_solves(apart, qa[0], qda[0], qdda[0]) == 2

    def formed_here(qa, qda, qdda):
        q, qd, qdd, _, _, S = dyn.kinematics(qa, qda, qdda)
        return dyn.projection(S)[0] @ (lie_opt.inverse_dynamics(arm, q, qd, qdd) - dyn.applied)

    tau, state = jax.jit(jax.vmap(dyn.torques_and_state))(qa, qda, qdda)
    assert_close(tau, jax.jit(jax.vmap(formed_here))(qa, qda, qdda), "lie_identity", "torques")
    for got, want in zip(state, jax.jit(jax.vmap(dyn.full_state))(qa, qda, qdda)):
        assert_close(got, want, "lie_identity", "full state")
    rocker = closed.ClosedChainDynamics(four_bar.replace(actuated=(2,)))
    z = jnp.zeros(1)
    tau, state = jax.jit(rocker.torques_and_state)(jnp.array([1.25]), z, z)
    assert np.all(np.isnan(np.asarray(tau)))
    assert int(state[3]) == int(jax.jit(rocker.full_state)(jnp.array([1.25]), z, z)[3]) != 0


@jax.jit
def _rower_parts(dyn, qa, qda, qdda):
    """Per state: every joint's (q, qd, qdd), the spanning tree's torques, the full constraint
    Jacobian (all rows), the closure residual and the actuator torques."""

    def one(qa, qda, qdda):
        q, qd, qdd, st = dyn.full_state(qa, qda, qdda)
        return (q, qd, qdd, st, lie_opt.inverse_dynamics(dyn.model, q, qd, qdd),
                closed.constraint_jacobian(dyn.model, q), closed.closure_residual(dyn.model, q),
                dyn.torques(qa, qda, qdda))

    return jax.vmap(one)(qa, qda, qdda)


@pytest.mark.parametrize("weighted", [False, True])
def test_rower_torques_balance_virtual_work_with_minimum_weighted_norm(weighted):
    """The rower (7 actuators, 5 dof, the oar load): at solved states, S (the null space of the
    full constraint Jacobian, computed here by SVD, with the independent block I) gives the
    reduced torques b = S^T (tau_red - tau_applied); the actuator torques satisfy
    S_A^T tau_A = b, leave a residual tau_red - tau_applied - E_A tau_A in the range of J^T
    (virtual work: least squares), and equal the minimum-W-norm solution (KKT solve and lstsq)
    for the test's W: the case study's identity, and a diagonal W of the test's own."""
    model = _rower()
    Wd = np.array([1.0, 2.0, 0.5, 3.0, 1.5, 0.8, 2.2]) if weighted else np.ones(7)
    dyn = closed.ClosedChainDynamics(model, weight=Wd, **ROWER_KW)
    applied = np.zeros(model.n)
    applied[model.joint_index("oar_pivot")] = -40.0
    indep = [model.joint_index(j) for j in models.ROWER_INDEPENDENT]
    act = list(model.actuated)
    qa, qda, qdda = _states(np.random.default_rng(8), dyn, 3, scale=0.2)
    for k, (q, qd, qdd, st, tau_tree, Jf, h, tau) in enumerate(
            zip(*(np.asarray(a) for a in _rower_parts(dyn, qa, qda, qdda)))):
        assert st == 0 and np.max(np.abs(h)) <= TOL["closure"]
        assert_close(q[indep], qa[k], "lie_identity", "independent joints")
        U, sv, Vt = np.linalg.svd(Jf)
        rank = int(np.sum(sv > 1e-9 * sv[0]))
        assert rank == model.n - len(indep)
        N = Vt[rank:].T  # (n, na) null space of J
        S = N @ np.linalg.inv(N[indep])
        assert_close(S @ qd[indep], qd, "closure_derivative", "qd = S qd_a")
        r = tau_tree - applied
        b = S.T @ r
        SA = S[act]
        assert_close(SA.T @ tau, b, "virtual_work", f"S_A^T tau_A = b, state {k}")
        resid = r.copy()
        resid[act] -= tau
        lam, *_ = np.linalg.lstsq(Jf.T, resid, rcond=None)
        assert_close(Jf.T @ lam, resid, "virtual_work", f"residual in range(J^T), state {k}")
        assert_close(tau, _weighted_min_norm(np.diag(Wd), SA, b), "virtual_work",
                     f"minimum weighted norm vs KKT solve, state {k}")
        y, *_ = np.linalg.lstsq(SA.T / np.sqrt(Wd)[None, :], b, rcond=None)
        assert_close(tau, y / np.sqrt(Wd), "virtual_work", f"minimum weighted norm vs lstsq, {k}")
        if weighted:
            assert np.max(np.abs(tau - _weighted_min_norm(np.eye(7), SA, b))) > 1e-3


# ------------------------------------------------------------------ torque derivatives
def _derivative_checks(dyn, h=1e-6):
    """Analytic and autodiff derivatives, and the central-difference evaluations, as separate
    programs (XLA compiles them faster apart than as one); the analytic torques and Jacobian at
    x are the last of the central-difference evaluations."""
    na = dyn.num_coordinates
    split = lambda x: (x[:na], x[na:2 * na], x[2 * na:])
    E = h * jnp.eye(3 * na)
    analytic = jax.jit(jax.vmap(lambda y: dyn.torques_and_jacobian(*split(y), "analytic")))
    effort = jax.jit(jax.vmap(lambda y: dyn.effort(*split(y))))
    autodiff = jax.jit(lambda x: dyn.torques_and_jacobian(*split(x), "autodiff"))
    hessian = jax.jit(lambda x, lam, method: dyn.contracted_hessian(*split(x), lam, method),
                      static_argnums=2)

    def one(x, lam):
        X = jnp.concatenate([x + E, x - E, x[None]])
        tP, DP = analytic(X)
        tau2, D2 = autodiff(x)
        return (tP[-1], tau2, DP[-1], D2, hessian(x, lam, "analytic"), hessian(x, lam, "autodiff"),
                tP, DP, effort(X))

    return one


@pytest.mark.parametrize("case", ["arm", "four_bar_redundant", "rower"])
def test_torque_derivatives_analytic_autodiff_fd(case, arm, four_bar):
    """The closed-chain torques' analytic first and second derivatives (no autodiff inside)
    against their autodiff twins and central finite differences, at a random feasible state of
    the closed-chain arm (exact actuation), a weighted redundantly actuated four-bar with an
    applied torque, and the rower (redundant, two weld loops, oar load). The effort is
    tau^T W tau with the test's W."""
    if case == "arm":
        dyn, W = closed.ClosedChainDynamics(arm), np.eye(3)
    elif case == "rower":
        dyn, W = closed.ClosedChainDynamics(_rower(), **ROWER_KW), np.eye(7)
    else:  # crank and rocker both actuated, 1 dof, weighted, with an applied torque
        dyn = closed.ClosedChainDynamics(four_bar.replace(actuated=(0, 2)), independent=("crank",),
                                         weight=[1.0, 3.0], applied_torques={"coupler": 0.3})
        W = np.diag([1.0, 3.0])
    rng = np.random.default_rng(3)
    qa, qda, qdda = (s[0] for s in _states(rng, dyn, 1))
    x = jnp.concatenate([qa, qda, qdda])
    lam = jnp.asarray(rng.normal(size=dyn.num_torques))
    h = 1e-6
    tau, tau2, D, D2, H, H2, tP, DP, eff = _derivative_checks(dyn, h)(x, lam)
    assert_close(tau, tau2, "closed_analytic_vs_autodiff", "tau")
    assert_close(D, D2, "closed_analytic_vs_autodiff", "dtau/dx_a")
    assert_close(H, H2, "closed_analytic_vs_autodiff", "lam . d2tau/dx_a2")
    k = x.shape[0]
    # central finite differences of tau and of lam . D (whose derivative is H)
    assert_close(D, ((tP[:k] - tP[k:2 * k]) / (2 * h)).T, "finite_difference", "dtau/dx_a vs FD")
    assert_close(H, ((DP[:k] - DP[k:2 * k]) / (2 * h)).transpose(0, 2, 1) @ lam,
                 "finite_difference", "H vs FD of lam . D")
    # the effort b^T (S_A^T W^-1 S_A)^-1 b is tau^T W tau, and its FD gradient is 2 D^T W tau
    assert_close(eff[-1], tau @ W @ tau, "virtual_work", "effort")
    assert_close(2 * D.T @ W @ tau, (eff[:k] - eff[k:2 * k]) / (2 * h), "finite_difference",
                 "effort gradient vs FD")


# ------------------------------------------------------------------ loads and replay
@pytest.mark.parametrize("case", ["arm", "four_bar_redundant"])
def test_external_wrench_on_closed_chain_obeys_virtual_work(case, arm, four_bar):
    """A constant wrench F on a link changes the actuator torques by exactly what virtual work
    demands: for every independent velocity u, the actuators' extra power (tau_F - tau_0) .
    qd_actuated(u) equals -F . V_link(u), the link's body twist taken from the world poses along
    the closed chain (jax.jvp of link_poses through the dependent solve). Static state, so only
    the load differs. Also: the problem's effort sees the load."""
    if case == "arm":
        model, kw = arm, {}
    else:
        model, kw = four_bar.replace(actuated=(0, 2)), dict(independent=("crank",), weight=[1.0, 3.0])
    rng = np.random.default_rng(11)
    link = model.n - 1
    F = np.zeros((model.n, 6))
    F[link] = rng.normal(size=6)
    dyn0 = closed.ClosedChainDynamics(model, **kw)
    dynF = closed.ClosedChainDynamics(model, f_ext=F, **kw)
    qa = _states(rng, dyn0, 1)[0][0]
    z = jnp.zeros_like(qa)
    d_tau = jax.jit(dynF.torques)(qa, z, z) - jax.jit(dyn0.torques)(qa, z, z)

    def pose(qa):
        q = dyn0.full_state(qa, z, z)[0]
        return lie_opt.link_poses(model, q)[link], q

    along = jax.jit(lambda u: jax.jvp(pose, (qa,), (u,)))
    for u in np.eye(qa.shape[0]):
        (T, _), (dT, dq) = along(jnp.asarray(u))
        V = lie_opt.lie.twist_vee(jnp.linalg.inv(T) @ dT)  # body twist (w, v)
        power = d_tau @ dq[jnp.asarray(model.actuated)]
        assert_close(power, -F[link] @ V, "virtual_work", f"{case}: virtual work, u = {u}")

    cs = dict(start=np.asarray(qa), goal=np.asarray(qa) + 0.05, duration=1.0, num_control_points=7)
    J0 = lie_opt.MinEffortProblem(model, **cs, **kw)
    JF = lie_opt.MinEffortProblem(model, **cs, f_ext=F, **kw)
    effort = jax.jit(lambda p: p.cost(p.initial_guess()))
    assert abs(float(effort(JF)) - float(effort(J0))) > 1e-3


def test_mujoco_replay_tracks_motion(arm):
    """Actuator torques of a smooth spline motion, applied in MuJoCo's forward simulation of
    closed_chain.xml (loop as a stiff equality: solref 0.002 1, solimp 0.9999 0.9999 0.001, RK4,
    dt 1e-3, from the file), reproduce the planned motion of all five joints."""
    mujoco = pytest.importorskip("mujoco")
    cs = models.case_study("closed_chain")
    p = lie_opt.MinEffortProblem(cs["model"], cs["start"], cs["goal"], cs["duration"],
                                 cs["num_control_points"])
    theta = p.initial_guess() + 0.1 * jnp.asarray(np.random.default_rng(5).normal(size=p.num_params))
    mj = mujoco.MjModel.from_xml_path(str(models.path("closed_chain")))
    dt, T = mj.opt.timestep, float(cs["duration"])
    steps = int(round(T / dt))
    # torque held over each RK4 step, evaluated at the step's midpoint
    mid = p.sample(theta, (np.arange(steps) + 0.5) * dt)
    plan = p.sample(theta, np.arange(steps + 1) * dt)
    tau = np.asarray(mid["tau"])
    assert np.all(np.asarray(plan["status"]) == 0)
    d = mujoco.MjData(mj)
    d.qpos[:] = np.asarray(plan["q_all"][0])
    d.qvel[:] = np.asarray(plan["qd_all"][0])
    err = 0.0
    for k in range(steps):
        d.ctrl[:] = tau[k]
        mujoco.mj_step(mj, d)
        err = max(err, float(np.max(np.abs(d.qpos - np.asarray(plan["q_all"][k + 1])))))
    print(f"MuJoCo replay: max |qpos - planned| = {err:.3e} rad over {steps} RK4 steps")
    assert err <= TOL["mujoco_replay"], err


# ------------------------------------------------------------------ statuses and bad input
def test_bad_input(four_bar, arm):
    # too few actuators
    with pytest.raises(ValueError, match="under-actuated"):
        closed.ClosedChainDynamics(four_bar, independent=("rocker", "crank"))
    # options of the dependent solve and the closure statuses, each named
    n = four_bar.n
    for name, value, message in [
        ("applied_torques", np.full(n, np.nan), "applied_torques: expected finite"),
        ("reference", np.full(n, np.nan), "reference: expected finite"),
        ("max_iter", -1, "max_iter: expected an int >= 0"),
        ("continuation_steps", 2.5, "continuation_steps: expected an int"),
        ("newton_tol", np.nan, "newton_tol: expected a finite number"),
        ("closure_tol", 0.0, "closure_tol: expected a finite number > 0"),
        ("singular_tol", -1.0, "singular_tol"),
        ("independent", [0, 1.5], "independent: expected an int"),
    ]:
        with pytest.raises(ValueError, match=message):
            closed.ClosedChainDynamics(four_bar, **{name: value})
    # an actuator singularity: the parallelogram's crank parallel to the upper arm (j3 - j2 = pi/2)
    dyn = closed.ClosedChainDynamics(arm)
    z = jnp.zeros(3)
    st = jax.jit(dyn.full_state)(jnp.array([0.0, 0.0, np.pi / 2]), z, z)[3]
    assert int(st) in (lie_opt.Status.SINGULAR_CLOSURE, lie_opt.Status.CLOSURE_NOT_CONVERGED)
    # a rocker-driven crank-rocker cannot close beyond the rocker's range: status, then the solver
    rocker = closed.ClosedChainDynamics(four_bar.replace(actuated=(2,)))
    st_ok, st_bad = (int(jax.jit(rocker.full_state)(jnp.array([a]), z[:1], z[:1])[3]) for a in (0.1, 1.25))
    assert st_ok == 0 and st_bad in (lie_opt.Status.CLOSURE_NOT_CONVERGED, lie_opt.Status.NON_FINITE)
    # what solve() does with the closure status of its final iterate (without compiling a solve)
    p = lie_opt.MinEffortProblem(four_bar.replace(actuated=(2,)), [0.0], [1.25], 1.0, 7)
    st = jax.jit(lambda th: p.dynamics.closure_status(*p.trajectory(th)))(p.initial_guess())
    assert int(st) in (lie_opt.Status.CLOSURE_NOT_CONVERGED, lie_opt.Status.NON_FINITE)
