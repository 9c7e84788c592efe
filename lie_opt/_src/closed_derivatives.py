"""Analytic first and contracted second derivatives of closed-chain actuator torques, with no
automatic differentiation inside (docs/closed_chains.md §6, §7; paper eqs. [61]-[78] and the
Appendix). Columns are x_a = (q_a, qd_a, qdd_a), 3 na of them; the autodiff twins are
:func:`lie_opt.autodiff.torques_and_jacobian` and :func:`lie_opt.autodiff.contracted_hessian`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from .closure import jacobian_jet, loop_frames
from .derivatives import first_order, inverse_dynamics_contracted_hessian

if TYPE_CHECKING:
    from .closed_dynamics import ClosedChainDynamics

__all__ = ["FirstOrderTerms", "first_order_terms", "kinematic_curvature", "torques_and_jacobian",
           "contracted_hessian", "torques_jacobian_and_hessian"]


class FirstOrderTerms(NamedTuple):
    """The closed chain's state and first-order terms at one sample (n joints, na independent,
    m actuators, r closure rows)."""

    q: Array  # (n,) every joint
    qd: Array  # (n,)
    qdd: Array  # (n,)
    E: Array  # (3n, 3na) d x_full / d x_a, block lower triangular with diagonal blocks S
    D_red: Array  # (n, 3n) the spanning tree's dtau/dx
    r: Array  # (n,) tau_red - tau_applied
    P: Array  # (m, n) the torque projection
    dP: Array  # (na, m, n) dP / dq_a,i
    Jp: Array  # (r, r) the dependent joints' constraint Jacobian
    Jp_inv: Array  # (r, r)
    S: Array  # (n, na) qd = S qd_a
    dS: Array  # (na, n, na) dS / dq_a,i
    jet: list  # the selected rows of J's jet along (S columns, unit vectors e_l, qd), 8 entries


def first_order_terms(dyn: "ClosedChainDynamics", qa: Array, qda: Array, qdda: Array) -> FirstOrderTerms:
    """Everything the analytic first derivatives need (docs/closed_chains.md §6)."""
    model, n, na = dyn.model, dyn.model.n, len(dyn.independent)
    rows = dyn.idx_rows
    q, qd, qdd, J, Jp, S = dyn.kinematics(qa, qda, qdda)
    Jp_inv = jnp.linalg.inv(Jp)
    # One jet serves the first and the second derivatives (unused entries are dead code in a
    # first-order program). u_i = dq / dq_a,i = S e_i; bits: 1 u_i, 2 e_l, 4 qd.
    jet = jacobian_jet(model, *loop_frames(model, q), [S.T, jnp.eye(n, dtype=q.dtype), qd[None]])
    jet = [X[..., rows, :] for X in jet]
    dJ_u, dJ_qd, d2J_uqd = jet[1][:, 0, 0], jet[4][0, 0, 0], jet[5][:, 0, 0]  # (na, r, n), (r, n), (na, r, n)
    dJ = jet[2][0, :, 0]  # (n, r, n): dJ / dq_l, so dJ[u] = sum_l u_l dJ[l]
    # dS_i = [0; -J_p^-1 dJ[u_i] S]
    dS = dyn.join(jnp.zeros((na, na, na), q.dtype), -jnp.einsum("pr,irn,nk->ipk", Jp_inv, dJ_u, S), axis=1)
    dqd_dqa = jnp.einsum("ink,k->ni", dS, qda)  # (n, na)
    # d qdd / d qd_a,i = [0; -J_p^-1 (dJ[u_i] qd + dJ[qd] u_i)]
    zero = jnp.zeros((na, na), q.dtype)
    dqdd_dqda = dyn.join(zero, -Jp_inv @ (jnp.einsum("irn,n->ri", dJ_u, qd) + dJ_qd @ S))
    # d qdd / d q_a,i (qdd_a fixed), from J qdd + dJ[qd] qd = 0 differentiated along u_i:
    dJ_dqd = jnp.einsum("li,lrn->irn", dqd_dqa, dJ)  # (na, r, n): dJ[d qd / d q_a,i]
    rhs = (jnp.einsum("irn,n->ri", dJ_u, qdd) + jnp.einsum("irn,n->ri", d2J_uqd + dJ_dqd, qd)
           + dJ_qd @ dqd_dqa)
    dqdd_dq = dyn.join(zero, -Jp_inv @ rhs)
    Z = jnp.zeros((n, na), q.dtype)
    E = jnp.block([[S, Z, Z], [dqd_dqa, S, Z], [dqdd_dq, dqdd_dqda, S]])  # (3n, 3na)
    tau_red, D_red = first_order(model, q, qd, qdd, dyn.f_ext)
    r = tau_red - dyn.applied
    P = dyn.projection(S)[0]
    dP = jax.vmap(lambda dS_i: dyn.projection_jet([S, dS_i])[1])(dS)  # (na, m, n)
    return FirstOrderTerms(q, qd, qdd, E, D_red, r, P, dP, Jp, Jp_inv, S, dS, jet)


def kinematic_curvature(dyn: "ClosedChainDynamics", t: FirstOrderTerms, g: Array, lam: Array) -> Array:
    """K[a, b] = g . d2x_full/dx_a dx_b + lam . (d2P/dx_a dx_b) r (3na, 3na), g = D_red^T nu:
    the closure identities differentiated twice, each solved for its dependent rows, and the
    projection's curvature by its jet (docs/closed_chains.md §7)."""
    n, na = dyn.model.n, len(dyn.independent)
    q, qd, qdd, S, E, r, dS = t.q, t.qd, t.qdd, t.S, t.E, t.r, t.dS
    Jp_inv = t.Jp_inv
    jet = t.jet  # bits: 1 s_i, 2 e_l, 4 qd
    dJ, dJqd = jet[2][0, :, 0], jet[6][0, :, 0]  # (n, r, n): d/dq_l of J and of dJ[qd]
    zero = jnp.zeros((2 * na, n) + dJ.shape[1:], q.dtype)  # q_a = 0 for the qd_a, qdd_a columns
    d2J = jnp.concatenate([jet[3][:, :, 0], zero])  # d2J[q_a, e_l] (3na, n, r, n)
    d3J = jnp.concatenate([jet[7][:, :, 0], zero])  # d3J[q_a, e_l, qd]
    Q, V, A = E[:n], E[n : 2 * n], E[2 * n :]  # (n, 3na): q_a, qd_a, qdd_a
    ein = jnp.einsum
    DJq, DJv = ein("ka,krn->arn", Q, dJ), ein("ka,krn->arn", V, dJ)  # dJ[q_a], dJ[qd_a]
    DJq_qd = ein("ka,krn->arn", Q, dJqd)  # d2J[q_a, qd]
    Jdot = ein("k,krn->rn", qd, dJ)
    dJ_qd, dJ_qdd = ein("krn,n->kr", dJ, qd), ein("krn,n->kr", dJ, qdd)
    dJqd_qd = ein("krn,n->kr", dJqd, qd)
    d2J_qd, d2J_qdd = ein("alrn,n->alr", d2J, qd), ein("alrn,n->alr", d2J, qdd)
    d3J_qd = ein("alrn,n->alr", d3J, qd)
    sym = lambda X: X + jnp.swapaxes(X, 0, 1)

    def solve(rhs, axis=-1):  # x with J x + rhs = 0 along `axis` (rows -> joints), x_indep = 0
        rhs = jnp.moveaxis(rhs, axis, -1)
        x = dyn.join(jnp.zeros(rhs.shape[:-1] + (na,), q.dtype), -rhs @ Jp_inv.T, axis=-1)
        return jnp.moveaxis(x, -1, axis)

    q2 = solve(ein("arn,nb->abr", DJq, Q))  # (3na, 3na, n)
    v2 = solve(
        ein("abk,kr->abr", q2, dJ_qd) + ein("alr,lb->abr", d2J_qd, Q) + sym(ein("arn,nb->abr", DJq, V))
    )
    a2 = solve(
        ein("alr,lb->abr", d2J_qdd + d3J_qd, Q) + ein("abk,kr->abr", q2, dJ_qdd + dJqd_qd)
        + sym(ein("arn,nb->abr", DJq, A) + ein("alr,lb->abr", d2J_qd, V)
              + ein("arn,nb->abr", DJq_qd + DJv, V))
        + ein("abk,kr->abr", v2, dJ_qd) + ein("rn,abn->abr", Jdot, v2)
    )
    K = ein("k,abk->ab", g[:n], q2) + ein("k,abk->ab", g[n : 2 * n], v2)
    K = K + ein("k,abk->ab", g[2 * n :], a2)
    # the projection's curvature (q_a, q_b block only)
    d2S = solve(
        ein("ilrn,lk,nj->ikrj", d2J[:na], S, S) + ein("ikm,mrn,nj->ikrj", q2[:na, :na], dJ, S)
        + ein("krn,inj->ikrj", DJq[:na], dS) + ein("irn,knj->ikrj", DJq[:na], dS), axis=-2
    )  # (na, na, n, na)
    d2P = jax.vmap(jax.vmap(lambda a, b, c: dyn.projection_jet([S, a, b, c])[3], (None, 0, 0)),
                   (0, None, 0))(dS, dS, d2S)
    return K + jnp.pad(ein("m,ikmn,n->ik", lam, d2P, r), [(0, 2 * na), (0, 2 * na)])


def _torques_and_jacobian(dyn: "ClosedChainDynamics", t: FirstOrderTerms) -> tuple[Array, Array]:
    D = t.P @ t.D_red @ t.E
    na = len(dyn.independent)
    return t.P @ t.r, D + jnp.pad(jnp.einsum("imn,n->mi", t.dP, t.r), [(0, 0), (0, 2 * na)])


def _contracted_hessian(dyn: "ClosedChainDynamics", t: FirstOrderTerms, lam: Array) -> Array:
    na = len(dyn.independent)
    nu = t.P.T @ lam
    C = inverse_dynamics_contracted_hessian(dyn.model, t.q, t.qd, t.qdd, nu, dyn.f_ext)
    Jnu = jnp.pad(jnp.einsum("imn,m->ni", t.dP, lam), [(0, 0), (0, 2 * na)])
    cross = Jnu.T @ (t.D_red @ t.E)
    H = t.E.T @ C @ t.E + cross + cross.T + kinematic_curvature(dyn, t, t.D_red.T @ nu, lam)
    return 0.5 * (H + H.T)


def torques_and_jacobian(dyn: "ClosedChainDynamics", qa: Array, qda: Array, qdda: Array) -> tuple[Array, Array]:
    """(tau_A (m,), D (m, 3na)): D = P D_red E + [dP_i r]_i on the q_a columns; NaN where the
    closure failed."""
    t = first_order_terms(dyn, qa, qda, qdda)
    return dyn.guard(t.q, t.Jp, *_torques_and_jacobian(dyn, t))


def contracted_hessian(dyn: "ClosedChainDynamics", qa: Array, qda: Array, qdda: Array, lam: Array) -> Array:
    """lam . d2 tau_A / dx_a2 (3na, 3na) = E^T C E + [Jnu^T D_red E + (.)^T] + K, with
    nu = P^T lam, C = nu . d2tau_red/dx2 (the tree's contracted pass), Jnu = d nu / dx_a and K
    the kinematic curvature (:func:`kinematic_curvature`)."""
    t = first_order_terms(dyn, qa, qda, qdda)
    return dyn.guard(t.q, t.Jp, _contracted_hessian(dyn, t, lam))[0]


def torques_jacobian_and_hessian(
    dyn: "ClosedChainDynamics", qa: Array, qda: Array, qdda: Array,
    torque_weights: Callable[[Array, Array], Array],
) -> tuple[Array, Array, Array]:
    """:func:`torques_and_jacobian` and :func:`contracted_hessian` at lam = torque_weights(tau,
    D), from one evaluation of the first-order terms."""
    t = first_order_terms(dyn, qa, qda, qdda)
    tau, D = _torques_and_jacobian(dyn, t)
    H = _contracted_hessian(dyn, t, torque_weights(tau, D))
    return dyn.guard(t.q, t.Jp, tau, D, H)
