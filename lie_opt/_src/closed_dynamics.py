"""Closed chains as a :class:`~lie_opt.Dynamics`: the dependent-joint solve, closure statuses
and actuator torques for exact and redundant actuation (docs/closed_chains.md §3, §4; paper
eqs. [26]-[46]). The analytic derivatives are in :mod:`closed_derivatives`.

A closed chain is its spanning tree (the reduced system: every joint treated as actuated) plus
loop closures; the spline coordinates are the independent joints q_a, the others q_p follow
from h(q_a, q_p) = 0. Every method is written for one state; batch with ``jax.vmap``.
"""

from __future__ import annotations

import functools
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from . import autodiff, closed_derivatives
from .closure import closure_residual, constraint_jacobian, constraint_jacobian_derivative, jet_inv
from .closure import jet_mul, residual_and_jacobian, select_rows
from .checks import check_count, check_f_ext, check_finite, check_nonnegative, check_weight
from .dynamics import inverse_dynamics
from .interface import Dynamics, check_derivatives
from .model import Model
from .pytree import pytree_dataclass, set_fields, static_field
from .status import Status

__all__ = ["ClosedChainDynamics", "permute"]


def permute(x: Array, order: np.ndarray, axis: int = 0) -> Array:
    """x[order] along ``axis`` for a static index array, as slices of x's consecutive runs and one
    concatenation (so that no array is built by scattering into zeros, which costs a loop under
    vmap on XLA's CPU backend)."""
    runs: list[list[int]] = []
    for k in np.asarray(order, dtype=int).tolist():
        if runs and runs[-1][1] == k:
            runs[-1][1] += 1
        else:
            runs.append([k, k + 1])
    if runs == [[0, x.shape[axis]]]:
        return x
    return jnp.concatenate([jax.lax.slice_in_dim(x, a, b, axis=axis) for a, b in runs], axis)


# ----------------------------------------------------------------------------- dependent solve
def _newton(dyn: ClosedChainDynamics, qa: Array, qp0: Array) -> Array:
    """q_p with h(q_a, q_p) = 0 on the assembly branch of the reference.

    Continuation first: the independent joints move from the reference to q_a in
    ``continuation_steps`` equal steps, with one Newton step on the closure rows at each (a
    predictor-corrector path following, so that q_p stays on the branch connected to the reference
    along the straight segment, and a large q_a - ref cannot jump to another assembly mode); the
    last of them is at q_a. Then Newton at q_a until |h|_inf <= ``newton_tol`` (plus one polishing
    step) or ``max_iter`` more steps. Each step's inf-norm is clipped to 0.5. Both phases are one
    loop, so a program holds one copy of the step."""
    ref_a = dyn.reference[dyn.idx_independent]
    K = dyn.continuation_steps

    def cond(c):
        k, _, hn = c
        return (k < K + dyn.max_iter) & (hn > dyn.newton_tol)

    def body(c):
        k, qp, _ = c
        frac = jnp.minimum((k + 1) / K, 1.0) if K > 0 else 1.0  # step k is at ref + frac (q_a - ref)
        h, J = residual_and_jacobian(dyn.model, dyn.assemble(ref_a + frac * (qa - ref_a), qp))
        h, J = h[dyn.idx_rows], J[dyn.idx_rows]
        step = jnp.linalg.solve(J[:, dyn.idx_dependent], h)
        scale = jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.max(jnp.abs(step)), 1e-300))
        qp_new = qp - jnp.where(jnp.all(jnp.isfinite(step)), step * scale, jnp.nan)
        # the residual at q_a BEFORE the step (=> one polishing step), inf while still on the path
        hn = jnp.where(k + 1 < K, jnp.inf, jnp.max(jnp.abs(h)))
        # hn = -1 marks a non-finite iterate: the loop stops and the status check reports it.
        return k + 1, qp_new, jnp.where(jnp.isfinite(jnp.sum(qp_new)), hn, -1.0)

    _, qp, _ = jax.lax.while_loop(cond, body, (0, qp0, jnp.inf))
    return qp


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _dependent_positions(static, leaves, qa):
    dyn = jax.tree_util.tree_unflatten(static, leaves)
    return _newton(dyn, qa, dyn.reference[dyn.idx_dependent])


@_dependent_positions.defjvp
def _dependent_positions_jvp(static, primals, tangents):
    """Implicit function theorem (docs/closed_chains.md §3): h(q_a, q_p; model) = 0 gives
    dq_p = -J_p^-1 (J_a dq_a + dh/dmodel . dmodel), the model's arrays (link lengths, frames)
    included; the reference only picks the branch and has no derivative."""
    leaves, qa = primals
    dleaves, dqa = tangents
    qp = _dependent_positions(static, leaves, qa)
    dyn = jax.tree_util.tree_unflatten(static, leaves)
    q = dyn.assemble(qa, qp)
    J = constraint_jacobian(dyn.model, q)[dyn.idx_rows]
    h_of = lambda lv: closure_residual(jax.tree_util.tree_unflatten(static, lv).model, q)[dyn.idx_rows]
    _, dh = jax.jvp(h_of, (leaves,), (dleaves,))
    dqp = -jnp.linalg.solve(J[:, dyn.idx_dependent], J[:, dyn.idx_independent] @ dqa + dh)
    return qp, dqp


@pytree_dataclass
class ClosedChainDynamics(Dynamics):
    """Actuator torques of a closed chain as functions of the independent joints' (q, qd, qdd)
    (paper eqs. [26]-[46]; docs/closed_chains.md §4).

    Args:
      model: a :class:`lie_opt.Model` with loop closures.
      independent: names (or indices) of the independent joints, the spline coordinates, in the
        order given. Default: the actuated joints (exact actuation). Required when there are more
        actuated joints than degrees of freedom (redundant actuation, e.g. the rower).
      weight: W (m,) or (m, m), SPD, over the actuated joints (model.actuated order) for the
        minimum-weighted-norm distribution of redundant actuation (default identity). Give the
        problem the same W: then tau^T W tau = b^T (S_A^T W^-1 S_A)^-1 b is the effort.
      applied_torques: known generalized forces on joints, (n,) or {joint name: value} (e.g. the
        rower's oar load {"oar_pivot": -40.0}); they help the actuators (tau_red - tau_applied).
      f_ext: optional (n, 6) constant link wrenches, each in its link's frame, on the tree.
      reference: (n,) configuration where closure rows are selected and the warm start of the
        dependent solve (default zeros; it should close the loops on the wanted assembly branch).
      max_iter, continuation_steps, newton_tol: the dependent solve (docs/closed_chains.md §3):
        ``continuation_steps`` path-following steps from the reference, then at most ``max_iter``
        Newton steps until |h|_inf <= ``newton_tol``.
      closure_tol: |h|_inf above which a sample is ``Status.CLOSURE_NOT_CONVERGED``;
      singular_tol: smallest singular value of J_p below which it is ``Status.SINGULAR_CLOSURE``.

    Torques are the ACTUATOR torques tau_A (m = len(model.actuated), model.actuated order):
    b = S^T (tau_red - tau_applied), S = [I; H] (rows in joint order), H = -J_p^-1 J_a,
    tau_A = W^-1 S_A (S_A^T W^-1 S_A)^-1 b.
    """

    model: Model
    weight_inv: Array  # (m, m) W^-1
    applied: Array  # (n,)
    f_ext: Array | None  # (n, 6) or None
    reference: Array  # (n,)
    independent: tuple[int, ...] = static_field()
    dependent: tuple[int, ...] = static_field()
    actuated_joints: tuple[int, ...] = static_field()
    rows: tuple[int, ...] = static_field()
    max_iter: int = static_field()
    continuation_steps: int = static_field()
    newton_tol: float = static_field()
    closure_tol: float = static_field()
    singular_tol: float = static_field()

    def __init__(
        self,
        model: Model,
        independent: Sequence[str | int] | None = None,
        weight: ArrayLike | None = None,
        applied_torques: ArrayLike | Mapping[str, float] | None = None,
        *,
        f_ext: ArrayLike | None = None,
        reference: ArrayLike | None = None,
        max_iter: int = 50,
        continuation_steps: int = 8,
        newton_tol: float = 1e-14,
        closure_tol: float = 1e-10,
        singular_tol: float = 1e-6,
    ):
        if not model.loops:
            raise ValueError("model: ClosedChainDynamics needs a model with loop closures")
        if any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(model)):
            raise ValueError(
                "model: a closed chain's closure rows are chosen from concrete numbers; build the "
                "problem with a concrete model, then pass the traced one to problem.with_model"
            )
        n = model.n
        act = tuple(model.actuated)
        if independent is None:
            indep = act
        else:
            indep = tuple(model.joint_index(j) if isinstance(j, str) else check_count("independent", j, 0)
                          for j in independent)
            if len(set(indep)) != len(indep) or any(not 0 <= j < n for j in indep):
                raise ValueError(f"independent: expected distinct joints, got {independent}")
        if len(act) < len(indep):
            raise ValueError(
                f"independent: {len(indep)} independent joints but only {len(act)} actuated: "
                "under-actuated closed chains are not supported"
            )
        ref = np.zeros(n) if reference is None else np.asarray(reference, dtype=np.float64)
        if ref.shape != (n,):
            raise ValueError(f"reference: expected shape ({n},), got {ref.shape}")
        check_finite("reference", ref)
        tau_app = np.zeros(n)
        if isinstance(applied_torques, Mapping):
            for name, val in applied_torques.items():
                tau_app[model.joint_index(name)] = float(val)
        elif applied_torques is not None:
            tau_app = np.asarray(applied_torques, dtype=np.float64)
            if tau_app.shape != (n,):
                raise ValueError(f"applied_torques: expected shape ({n},) or a dict, got {tau_app.shape}")
        check_finite("applied_torques", tau_app)
        set_fields(
            self,
            model=model,
            weight_inv=jnp.asarray(np.linalg.inv(check_weight("weight", weight, len(act)))),
            applied=jnp.asarray(tau_app),
            f_ext=check_f_ext(model, f_ext),
            reference=jnp.asarray(ref),
            independent=indep,
            dependent=tuple(j for j in range(n) if j not in indep),
            actuated_joints=act,
            rows=select_rows(model, indep, ref),
            max_iter=check_count("max_iter", max_iter, 0),
            continuation_steps=check_count("continuation_steps", continuation_steps, 0),
            newton_tol=float(check_nonnegative("newton_tol", newton_tol)),
            closure_tol=float(check_nonnegative("closure_tol", closure_tol, positive=True)),
            singular_tol=float(check_nonnegative("singular_tol", singular_tol)),
        )

    # ------------------------------------------------------------------ static indices
    @property
    def idx_independent(self) -> np.ndarray:
        return np.asarray(self.independent, dtype=int)

    @property
    def idx_dependent(self) -> np.ndarray:
        return np.asarray(self.dependent, dtype=int)

    @property
    def idx_rows(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=int)

    @property
    def idx_actuated(self) -> np.ndarray:
        return np.asarray(self.actuated_joints, dtype=int)

    def assemble(self, qa: Array, qp: Array) -> Array:
        """Every joint's value (n,) from the independent (na,) and dependent (n - na,) ones."""
        return self.join(qa, qp)

    def join(self, independent: Array, dependent: Array, axis: int = 0) -> Array:
        """The array in joint order (n along ``axis``) from its independent (na) and dependent
        (n - na) parts along ``axis``, by static slices (no scatter: under vmap XLA's CPU backend
        turns every scatter into a loop)."""
        order = np.argsort(np.asarray(self.independent + self.dependent, dtype=int))
        return permute(jnp.concatenate([independent, dependent], axis), order, axis)

    # ------------------------------------------------------------------ the interface
    @property
    def num_coordinates(self) -> int:
        return len(self.independent)

    @property
    def num_torques(self) -> int:
        return len(self.actuated_joints)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(self.model.joint_names[j] for j in self.independent)

    @property
    def torque_names(self) -> tuple[str, ...]:
        return tuple(self.model.joint_names[j] for j in self.actuated_joints)

    @property
    def coordinate_range(self) -> Array:
        rng = self.model.joint_range
        if isinstance(rng, jax.core.Tracer):
            return rng[self.idx_independent]
        return jnp.asarray(np.asarray(rng)[self.idx_independent])  # no op-by-op dispatch

    def dependent_positions(self, qa: Array) -> Array:
        """q_p(q_a) (n - na,) by the dependent solve; differentiable (implicit function theorem)."""
        leaves, static = jax.tree_util.tree_flatten(self)
        return _dependent_positions(static, leaves, qa)

    def kinematics(self, qa: Array, qda: Array, qdda: Array):
        """Every joint's (q, qd, qdd) (n,), the selected J (r, n), J_p (r, r) and S (n, na):
        q_p by the dependent solve, qd = S qd_a, qdd = S qdd_a - [0; J_p^-1 Jdot qd]."""
        qp = self.dependent_positions(qa)
        q = self.assemble(qa, qp)
        J = constraint_jacobian(self.model, q)[self.idx_rows]
        Jp, Ja = J[:, self.idx_dependent], J[:, self.idx_independent]
        H = -jnp.linalg.solve(Jp, Ja)
        na = len(self.independent)
        S = self.join(jnp.eye(na, dtype=qa.dtype), H)
        qd = S @ qda
        w = constraint_jacobian_derivative(self.model, q, qd)[self.idx_rows] @ qd  # Jdot qd
        qdd = S @ qdda + self.join(jnp.zeros(na, q.dtype), -jnp.linalg.solve(Jp, w))
        return q, qd, qdd, J, Jp, S

    def full_state(self, qa, qda, qdda):
        q, qd, qdd, _, Jp, _ = self.kinematics(qa, qda, qdda)
        return q, qd, qdd, self.sample_status(q, Jp)

    def sample_status(self, q: Array, Jp: Array) -> Array:
        """The :class:`Status` of one closed configuration q (n,) with dependent block J_p."""
        h = jnp.max(jnp.abs(closure_residual(self.model, q)[self.idx_rows]))
        smin = jnp.linalg.svd(Jp, compute_uv=False)[-1]
        st = jnp.where(jnp.isfinite(h) & jnp.isfinite(smin), Status.CONVERGED, Status.NON_FINITE)
        ok = st == Status.CONVERGED
        st = jnp.where(ok & ~(h <= self.closure_tol), Status.CLOSURE_NOT_CONVERGED, st)
        st = jnp.where((st == Status.CONVERGED) & (smin < self.singular_tol), Status.SINGULAR_CLOSURE, st)
        return st.astype(jnp.int32)

    def closure_status(self, qa, qda, qdda) -> Array:
        statuses = jax.vmap(self.full_state)(qa, qda, qdda)[3]
        return jnp.max(statuses).astype(jnp.int32)

    # ------------------------------------------------------------------ torques
    def projection(self, S: Array) -> tuple[Array, Array, Array]:
        """P (m, n) with tau_A = P (tau_red - tau_applied): P = T S^T, T = W^-1 S_A M^-1,
        M = S_A^T W^-1 S_A (eqs. [64]-[73]); also T and M."""
        SA = S[self.idx_actuated]
        Wi = self.weight_inv
        M = SA.T @ Wi @ SA
        T = Wi @ SA @ jnp.linalg.inv(M)
        return T @ S.T, T, M

    def projection_jet(self, S: list) -> list:
        """Jet of P (docs/closed_chains.md §5) from a jet of S: the Leibniz rule through
        P = T S^T, T = W^-1 S_A M^-1, M = S_A^T W^-1 S_A ([64]-[73])."""
        WiSA = [self.weight_inv @ X[self.idx_actuated] for X in S]
        Mi = jet_inv(jet_mul([X[self.idx_actuated].T for X in S], WiSA))
        return jet_mul(jet_mul(WiSA, Mi), [X.T for X in S])

    def reduced_torques(self, q: Array, qd: Array, qdd: Array) -> Array:
        """tau_red - tau_applied (n,): the spanning tree's torques less the applied ones."""
        return inverse_dynamics(self.model, q, qd, qdd, self.f_ext) - self.applied

    def guard(
        self, q: Array, Jp: Array, *arrays: Array, status: Array | None = None
    ) -> tuple[Array, ...]:
        """NaN where the closure failed (``status``, default this sample's), so a cost evaluated
        there is not finite and a line search backs off instead of accepting a point off the
        constraint manifold."""
        ok = (self.sample_status(q, Jp) if status is None else status) == Status.CONVERGED
        return tuple(jnp.where(ok, a, jnp.nan) for a in arrays)

    def torques(self, qa, qd_a, qdd_a):
        return self.torques_and_state(qa, qd_a, qdd_a)[0]

    def torques_and_state(self, qa, qd_a, qdd_a):
        """The torques and the full state from one dependent solve."""
        q, qd, qdd, _, Jp, S = self.kinematics(qa, qd_a, qdd_a)
        status = self.sample_status(q, Jp)
        P, _, _ = self.projection(S)
        tau = self.guard(q, Jp, P @ self.reduced_torques(q, qd, qdd), status=status)[0]
        return tau, (q, qd, qdd, status)

    def effort(self, qa: Array, qd_a: Array, qdd_a: Array) -> Array:
        """b^T (S_A^T W^-1 S_A)^-1 b = tau_A^T W tau_A, the minimum weighted effort (eq. [46])."""
        q, qd, qdd, _, _, S = self.kinematics(qa, qd_a, qdd_a)
        b = S.T @ self.reduced_torques(q, qd, qdd)
        _, _, M = self.projection(S)
        return b @ jnp.linalg.solve(M, b)

    def constraint_forces(self, qa: Array, qd_a: Array, qdd_a: Array) -> Array:
        """lambda (r,) with tau_red - tau_applied = E_A tau_A + J^T lambda ([37])."""
        q, qd, qdd, J, Jp, S = self.kinematics(qa, qd_a, qdd_a)
        P, _, _ = self.projection(S)
        r = self.reduced_torques(q, qd, qdd)
        resid = r.at[self.idx_actuated].add(-(P @ r))
        return jnp.linalg.solve(Jp.T, resid[self.idx_dependent])

    # ------------------------------------------------------------------ derivatives
    def torques_and_jacobian(self, qa, qda, qdda, derivatives: str = "analytic"):
        check_derivatives(derivatives)
        if derivatives == "autodiff":
            return autodiff.torques_and_jacobian(self, qa, qda, qdda)
        return closed_derivatives.torques_and_jacobian(self, qa, qda, qdda)

    def contracted_hessian(self, qa, qda, qdda, lam, derivatives: str = "analytic"):
        check_derivatives(derivatives)
        if derivatives == "autodiff":
            return autodiff.contracted_hessian(self, qa, qda, qdda, lam)
        return closed_derivatives.contracted_hessian(self, qa, qda, qdda, lam)

    def torques_jacobian_and_hessian(self, qa, qda, qdda, torque_weights, derivatives: str = "analytic"):
        check_derivatives(derivatives)
        if derivatives == "autodiff":
            return super().torques_jacobian_and_hessian(qa, qda, qdda, torque_weights, derivatives)
        return closed_derivatives.torques_jacobian_and_hessian(self, qa, qda, qdda, torque_weights)

