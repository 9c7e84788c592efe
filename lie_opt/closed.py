"""Closed kinematic chains: loop-closure kinematics, the dependent-joint solve, closed-chain
actuator torques (exact and redundant actuation) and their derivatives (THEORY.md section 7;
paper eqs. [26]-[46], [61]-[86] and the Appendix).

A closed chain is its spanning tree (the reduced system: :class:`lie_opt.Model` with every joint
treated as actuated) plus loop closures (:class:`lie_opt.LoopClosure`): frame A on ``link_a``
must coincide with frame B on ``link_b``.

Kinematics. With T_wA = T_world_linka frame_a (likewise B) the residual of one loop is

    weld:    h = log(T_wA^-1 T_wB)            (6 rows, (w, v))
    connect: h = R_wA^T (p_wB - p_wA)          (3 rows: the v part of the weld residual's frame)

and the constraint Jacobian J(q) (rows x n) maps qd to the twist of B relative to A expressed in
frame A, J = Ad_{T_wA^-1} (J^s_B - J^s_A), J^s the space Jacobian (column j = Ad_{T_wj} S_j on
the path to the link, zero elsewhere). At a closed configuration J = dh/dq exactly (the Newton
solve and the implicit-function derivatives rely on this; off the constraint manifold J is the
Newton iteration's approximation of dh/dq, which keeps its quadratic convergence).

Derivatives of J (Appendix [79]-[86]): in space coordinates dJ^s_j / dq_k = ad_{J^s_k} J^s_j for
k a strict ancestor of j, else 0; and d Ad_{T_wA^-1} / dq_k = -Ad_{T_wA^-1} ad_{J^s_{A,k}}. Applied
recursively with the Leibniz rule they give every mixed directional derivative D^m J[u_1..u_m]
(:func:`constraint_jacobian_jet`; no n x n x n tensors); the closed-chain second derivatives use
them up to m = 3.

Row selection (build time, outside jit). Planar loops give rows with identically zero Jacobian
(and a weld in a plane has 3 of its 6 rows independent). The rows kept are chosen ONCE, at the
reference configuration ``reference`` (default q = 0): the rank r of the stacked J is found by an
SVD (singular values above 1e-9 times the largest); r must equal the number of dependent joints
(else ValueError "inconsistent numbers of constraints and dependent joints"); then r rows are
chosen by a column-pivoted QR of J_p^T (J_p: the dependent joints' columns), which makes J_p
restricted to those rows non-singular at the reference, and kept in their original order.

Every function here is written for one state; batch with ``jax.vmap``.
"""

from __future__ import annotations

import functools
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from jax import Array
from jax.typing import ArrayLike

from . import derivatives as _derivs
from . import lie
from .dynamics import ancestor_mask, check_f_ext, inverse_dynamics, link_poses, space_frames
from .model import Model, instance_pytree as _pytree

__all__ = [
    "ClosedChainDynamics",
    "ClosureStatus",
    "closure_residual",
    "constraint_jacobian",
    "constraint_jacobian_derivative",
    "constraint_jacobian_jet",
    "constraint_jacobian_second_derivative",
    "select_rows",
]


class ClosureStatus:
    """Per-sample codes of the dependent-joint solve (int32)."""

    OK = 0
    NOT_CONVERGED = 1  # Newton did not reach the closure tolerance (unreachable pose / far branch)
    SINGULAR = 2  # smallest singular value of J_p below ``singular_tol``: actuator singularity
    NON_FINITE = 3


# ----------------------------------------------------------------------------- kinematics
def _all_rows(model: Model) -> list[tuple[int, int]]:
    """(loop index, twist row 0..5) for every row before selection, loops in order."""
    return [(k, r) for k, loop in enumerate(model.loops) for r in loop.rows]


def _path_mask(model: Model, link: int) -> np.ndarray:
    m = np.zeros(model.n)
    if link >= 0:
        m[list(model.ancestors(link))] = 1.0
    return m


def _loop_frame(T: Array, link: int, offset: Array) -> Array:
    return offset if link < 0 else T[link] @ offset


def closure_residual(model: Model, q: ArrayLike) -> Array:
    """All loops' residuals stacked (before row selection): 6 rows (w, v) per weld, 3 per connect.

    weld: log(T_wA^-1 T_wB); connect: R_wA^T (p_wB - p_wA) (the v rows of the weld twist's frame).
    """
    T = link_poses(model, jnp.asarray(q))
    return jnp.concatenate([_loop_residual(T, loop) for loop in model.loops])


def _loop_residual(T: Array, loop) -> Array:
    """One loop's residual from the link poses T (see :func:`closure_residual`)."""
    TA = _loop_frame(T, loop.link_a, loop.frame_a)
    TB = _loop_frame(T, loop.link_b, loop.frame_b)
    if loop.kind == "weld":
        return lie.log(lie.inverse(TA) @ TB)
    return TA[:3, :3].T @ (TB[:3, 3] - TA[:3, 3])


class _LoopTerms:
    """Per-loop quantities shared by J and its derivatives: Y = Ad_{T_wA^-1}, dJs = J^s_B - J^s_A
    (6, n) as sigma_j Js_j, and the path masks."""

    def __init__(self, model: Model, T: Array, Js: Array, loop):
        self.inA = jnp.asarray(_path_mask(model, loop.link_a))
        inB = jnp.asarray(_path_mask(model, loop.link_b))
        self.sigma = inB - self.inA  # common path cancels
        TA = _loop_frame(T, loop.link_a, loop.frame_a)
        self.Y = lie.Ad_inv(TA)
        self.dJs = (Js * self.sigma[:, None]).T  # (6, n)
        self.rows = np.asarray(loop.rows)


def _loop_list(model, q):
    T, Js = space_frames(model, q)
    return Js, [_LoopTerms(model, T, Js, loop) for loop in model.loops]


def _residual_and_jacobian(model: Model, q: Array) -> tuple[Array, Array]:
    """(closure_residual, constraint_jacobian) from one forward-kinematics pass."""
    T, Js = space_frames(model, q)
    h = [_loop_residual(T, loop) for loop in model.loops]
    J = [(L.Y @ L.dJs)[L.rows] for L in (_LoopTerms(model, T, Js, loop) for loop in model.loops)]
    return jnp.concatenate(h), jnp.concatenate(J)


def constraint_jacobian(model: Model, q: ArrayLike) -> Array:
    """J(q) (rows, n), all rows of all loops: J = Ad_{T_wA^-1} (J^s_B - J^s_A) per loop ([26]-[28])."""
    _, loops = _loop_list(model, jnp.asarray(q))
    return jnp.concatenate([(L.Y @ L.dJs)[L.rows] for L in loops])


# Mixed directional derivatives by subset jets. For directions u_0..u_{m-1}, a jet of X is the
# list of D_S X for every subset S of the directions (index = bitmask, D_0 X = X). Products follow
# the Leibniz rule over subsets, D_S (A B) = sum_{T subset S} D_T A D_{S-T} B, so derivatives of any
# order come from the first-order identities alone (Appendix [79]-[86]).
def _submasks(S: int):
    """Every subset T of the bitmask S (S itself and 0 included)."""
    T = S
    while True:
        yield T
        if T == 0:
            return
        T = (T - 1) & S


def _jet_mul(A: list, B: list, mul=jnp.matmul) -> list:
    """Jet of A B (Leibniz over subsets)."""
    return [sum(mul(A[T], B[S ^ T]) for T in _submasks(S)) for S in range(len(A))]


def _jet_inv(A: list) -> list:
    """Jet of A^-1: from D_S (A X) = 0, X_S = -X_0 sum_{T subset S, T != 0} A_T X_{S-T}."""
    X = [jnp.linalg.inv(A[0])]
    for S in range(1, len(A)):
        X.append(-X[0] @ sum(A[T] @ X[S ^ T] for T in _submasks(S) if T))
    return X


def _bracket(V: Array, W: Array) -> Array:
    """Row-wise Lie bracket [V, W] = ad_V W = (w x w', w x v' + v x w') of (..., 6) twists (w, v)."""
    w, v, w2, v2 = V[..., :3], V[..., 3:], W[..., :3], W[..., 3:]
    return jnp.concatenate([jnp.cross(w, w2), jnp.cross(w, v2) + jnp.cross(v, w2)], -1)


def constraint_jacobian_jet(model: Model, q: ArrayLike, directions: ArrayLike) -> Array:
    """All mixed directional derivatives of J along subsets of ``directions`` (m, n):
    (2^m, rows, n), entry S (a bitmask over the directions) = D^|S| J [u_i, i in S]; entry 0 = J.

    From the two first-order identities of the Appendix ([79]-[86]), applied recursively:
    D_u Js_j = [Vp_j(u), Js_j] with Vp_j(u) = sum_{k strict ancestor of j} u_k Js_k (linear in
    Js, so D_T Vp_j(u) = sum_k u_k D_T Js_k), and D_u Y = -Y ad_{V_A(u)} for Y = Ad_{T_wA^-1},
    V_A(u) = sum_{k in path(A)} u_k Js_k; then J = Y (J^s_B - J^s_A) by the Leibniz rule."""
    U = jnp.atleast_2d(jnp.asarray(directions))
    jet = _jacobian_jet(model, *_loop_list(model, jnp.asarray(q)), [u[None] for u in U])
    return jnp.stack([d.reshape(d.shape[-2:]) for d in jet])


def _jacobian_jet(model: Model, Js: Array, loops: list, families: list) -> list:
    """:func:`constraint_jacobian_jet` for m FAMILIES of directions (k_i, n) at once, from the frames
    of :func:`_loop_list`: entry S has shape (d_0, ..., d_{m-1}, rows, n) with d_i = k_i for i in S,
    else 1 (derivatives along every combination of one direction per family in S, by broadcasting)."""
    strict = jnp.asarray(ancestor_mask(model) - np.eye(model.n))
    m = len(families)
    U = [f.reshape((1,) * i + f.shape[:1] + (1,) * (m - 1 - i) + f.shape[1:]) for i, f in enumerate(families)]
    D = [Js.reshape((1,) * m + Js.shape)]  # D[S] = D_S Js, (..., n, 6)
    for S in range(1, 2**m):
        i = (S & -S).bit_length() - 1  # peel the lowest direction: D_S = D_{S'} D_{u_i}
        rest, u = S ^ (1 << i), U[i][..., None]
        D.append(sum(_bracket(jnp.einsum("jk,...kc->...jc", strict, D[T] * u), D[rest ^ T])
                     for T in _submasks(rest)))
    out = []
    for L in loops:
        Y = [L.Y]
        for S in range(1, 2**m):
            i = (S & -S).bit_length() - 1
            rest, w = S ^ (1 << i), (U[i] * L.inA)[..., None]
            Y.append(-sum(Y[T] @ lie.ad((D[rest ^ T] * w).sum(-2)) for T in _submasks(rest)))
        dJs = [jnp.swapaxes(d * L.sigma[:, None], -1, -2) for d in D]  # (..., 6, n)
        out.append([X[..., L.rows, :] for X in _jet_mul(Y, dJs)])
    return [jnp.concatenate(parts, axis=-2) for parts in zip(*out)]


def constraint_jacobian_derivative(model: Model, q: ArrayLike, u: ArrayLike) -> Array:
    """dJ/dq [u] = sum_k (dJ/dq_k) u_k (rows, n), Appendix [79]-[86] (see
    :func:`constraint_jacobian_jet`). Equals ``jax.jvp(constraint_jacobian, (q,), (u,))``."""
    return constraint_jacobian_jet(model, q, jnp.stack([jnp.asarray(u)]))[1]


def constraint_jacobian_second_derivative(model: Model, q: ArrayLike, u: ArrayLike, v: ArrayLike) -> Array:
    """d2J/dq2 [u, v] (rows, n), symmetric in (u, v) (see :func:`constraint_jacobian_jet`)."""
    return constraint_jacobian_jet(model, q, jnp.stack([jnp.asarray(u), jnp.asarray(v)]))[3]


def select_rows(
    model: Model, independent: Sequence[int], reference: ArrayLike | None = None, rank_tol: float = 1e-9
) -> tuple[int, ...]:
    """Indices of the independent closure rows (into :func:`constraint_jacobian`'s rows), chosen
    once at ``reference`` (default q = 0); see the module docstring for the rule. Outside jit."""
    n = model.n
    dep = [j for j in range(n) if j not in independent]
    q0 = np.zeros(n) if reference is None else np.asarray(reference, dtype=np.float64)
    J = np.asarray(constraint_jacobian(model, jnp.asarray(q0)))
    s = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(s > rank_tol * max(s[0], 1.0))) if s.size else 0
    if rank != len(dep):
        raise ValueError(
            f"independent: inconsistent numbers of constraints and dependent joints: the loop "
            f"closures have {rank} independent rows (of {J.shape[0]}) at the reference "
            f"configuration, but {len(dep)} joints are dependent ({n} joints, "
            f"{len(independent)} independent: {[model.joint_names[i] for i in independent]})"
        )
    if not dep:
        return ()
    _, R, piv = scipy.linalg.qr(J[:, dep].T, pivoting=True)
    diag = np.abs(np.diag(R))[: len(dep)]
    if diag.size < len(dep) or diag[-1] <= rank_tol * max(diag[0], 1.0):
        raise ValueError(
            "independent: the dependent joints' constraint Jacobian J_p is singular at the "
            "reference configuration (an actuator singularity there); choose other independent "
            "joints or pass another `reference`"
        )
    return tuple(sorted(int(p) for p in piv[: len(dep)]))


# ----------------------------------------------------------------------------- dependent solve
def _newton(dyn: "ClosedChainDynamics", qa: Array, qp0: Array) -> Array:
    """q_p with h(q_a, q_p) = 0 on the assembly branch of the reference.

    Continuation first: the independent joints move from the reference to q_a in
    ``continuation_steps`` equal steps, with one Newton step on the closure rows after each (a
    predictor-corrector path following, so that q_p stays on the branch connected to the reference
    along the straight segment, and a large q_a - ref cannot jump to another assembly mode).
    Then Newton at q_a until |h|_inf <= 1e-14 (plus one polishing step) or ``max_iter`` steps.
    Each step's inf-norm is clipped to 0.5."""
    ref_a = dyn.reference[dyn._indep]

    def newton_step(qa_t, qp):
        h, J = _residual_and_jacobian(dyn.model, dyn._assemble(qa_t, qp))
        h, J = h[dyn._rows], J[dyn._rows]
        step = jnp.linalg.solve(J[:, dyn._dep], h)
        scale = jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.max(jnp.abs(step)), 1e-300))
        step = jnp.where(jnp.all(jnp.isfinite(step)), step * scale, jnp.nan)
        return qp - step, jnp.max(jnp.abs(h))

    K = dyn.continuation_steps
    if K > 0:
        qp0 = jax.lax.fori_loop(
            1, K + 1, lambda k, qp: newton_step(ref_a + (k / K) * (qa - ref_a), qp)[0], qp0
        )

    def cond(c):
        k, _, hn = c
        return (k < dyn.max_iter) & (hn > 1e-14)

    def body(c):
        k, qp, _ = c
        qp_new, hn = newton_step(qa, qp)  # hn: residual BEFORE the step (=> one polishing step)
        return k + 1, qp_new, jnp.where(jnp.isfinite(jnp.sum(qp_new)), hn, -1.0)

    # hn = -1 marks a non-finite iterate: the loop stops and the status check reports it.
    _, qp, _ = jax.lax.while_loop(cond, body, (0, qp0, jnp.inf))
    return qp


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _dependent_positions(static, leaves, qa):
    dyn = jax.tree_util.tree_unflatten(static, leaves)
    return _newton(dyn, qa, dyn.reference[dyn._dep])


@_dependent_positions.defjvp
def _dependent_positions_jvp(static, primals, tangents):
    """Implicit function theorem: h(q_a, q_p(q_a)) = 0 => dq_p = -J_p^-1 J_a dq_a = H dq_a.
    The model and reference are not differentiated (their tangents are ignored)."""
    leaves, qa = primals
    _, dqa = tangents
    qp = _dependent_positions(static, leaves, qa)
    dyn = jax.tree_util.tree_unflatten(static, leaves)
    J = constraint_jacobian(dyn.model, dyn._assemble(qa, qp))[dyn._rows]
    dqp = -jnp.linalg.solve(J[:, dyn._dep], J[:, dyn._indep] @ dqa)
    return qp, dqp


@_pytree
class ClosedChainDynamics:
    """Actuator torques of a closed chain as functions of the independent joints' (q, qd, qdd)
    (paper eqs. [26]-[46]; THEORY.md section 7). Implements the problem's dynamics protocol.

    Args:
      model: a :class:`lie_opt.Model` with loop closures.
      independent: names (or indices) of the independent joints, the spline coordinates, in the
        order given. Default: the actuated joints (exact actuation). Required when there are more
        actuated joints than degrees of freedom (redundant actuation, e.g. the rower).
      weight: W (m,) or (m, m), SPD, over the actuated joints (model.actuated order) for the
        minimum-weighted-norm distribution of redundant actuation (default identity). Give the
        problem the same W (``MinEffortProblem(..., dynamics=ClosedChainDynamics(model,
        weight=W), weight=W)``): then tau^T W tau = b^T (S_A^T W^-1 S_A)^-1 b is the effort.
      applied_torques: known generalized forces on joints, (n,) or {joint name: value} (e.g. the
        rower's oar load {"oar_pivot": -40.0}); they help the actuators (tau_red - tau_applied).
      f_ext: optional (n, 6) constant link wrenches, passed to the tree RNEA.
      reference: (n,) configuration where closure rows are selected and the Newton warm start
        for q_p (default zeros; it should close the loops on the wanted assembly branch).
      max_iter: Newton iterations at most (default 50) after ``continuation_steps`` (8)
        path-following steps from the reference (see :func:`_newton`); closure_tol: |h|_inf above
        which a sample is NOT_CONVERGED (1e-10); singular_tol: smallest singular value of J_p
        below which it is SINGULAR (1e-6).

    Torques are the ACTUATOR torques tau_A (m = len(model.actuated), model.actuated order):
      b = S^T (tau_red - tau_applied), S = [I; H] (rows in joint order), H = -J_p^-1 J_a,
      tau_A = W^-1 S_A (S_A^T W^-1 S_A)^-1 b   (exact actuation: S_A square, tau_A = S_A^-T b;
      for independent = actuated, tau_A = b = tau_red,a + H^T tau_red,p, [29]-[31]).

    Derivatives (columns x_a = (q_a, qd_a, qdd_a), 3 na):
      ``derivatives="autodiff"``: ``jax.jacfwd`` / ``jax.hessian`` of :meth:`torques` through the
      implicit-function custom_jvp of the dependent solve (exact).
      ``derivatives="analytic"``: no automatic differentiation anywhere. First order: the tree's
      recursive first-order pass (``derivatives.first_order``), the closure's implicit
      derivatives (S, dS and the acceleration-level terms, from the Appendix identities for
      D^m J) and the derivative of the projection tau_A = P tau_red ([61]-[63], [74]-[78]).
      Second order (:meth:`contracted_hessian`): the tree's analytic contracted pass for the
      dynamics, the first-order terms for the cross terms, and the closure identities
      differentiated twice for the kinematic curvature (:meth:`_kinematic_curvature`).
    """

    _leaves = ("model", "weight_inv", "applied", "f_ext", "reference")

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
        closure_tol: float = 1e-10,
        singular_tol: float = 1e-6,
    ):
        if not model.loops:
            raise ValueError("model: ClosedChainDynamics needs a model with loop closures")
        n = model.n
        act = tuple(model.actuated)
        if independent is None:
            indep = act
        else:
            indep = tuple(model.joint_index(j) if isinstance(j, str) else int(j) for j in independent)
            if len(set(indep)) != len(indep) or any(not 0 <= j < n for j in indep):
                raise ValueError(f"independent: expected distinct joints, got {independent}")
        if len(act) < len(indep):
            raise ValueError(
                f"independent: {len(indep)} independent joints but only {len(act)} actuated: "
                "under-actuated closed chains are not supported"
            )
        self.model = model
        self.independent = indep
        self.dependent = tuple(j for j in range(n) if j not in indep)
        self.actuated_joints = act
        self.max_iter = int(max_iter)
        self.continuation_steps = int(continuation_steps)
        self.closure_tol = float(closure_tol)
        self.singular_tol = float(singular_tol)
        ref = np.zeros(n) if reference is None else np.asarray(reference, dtype=np.float64)
        if ref.shape != (n,):
            raise ValueError(f"reference: expected shape ({n},), got {ref.shape}")
        self.reference = jnp.asarray(ref)
        self.rows = select_rows(model, indep, ref)
        m = len(act)
        if weight is None:
            w = np.eye(m)
        else:
            w = np.asarray(weight, dtype=np.float64)
            w = np.diag(w) if w.shape == (m,) else w
            if w.shape != (m, m) or not np.allclose(w, w.T) or np.linalg.eigvalsh(w)[0] <= 0:
                raise ValueError(f"weight: expected an SPD ({m},) or ({m}, {m}) weight, got shape {w.shape}")
        self.weight_inv = jnp.asarray(np.linalg.inv(w))
        tau_app = np.zeros(n)
        if isinstance(applied_torques, Mapping):
            for name, val in applied_torques.items():
                tau_app[model.joint_index(name)] = float(val)
        elif applied_torques is not None:
            tau_app = np.asarray(applied_torques, dtype=np.float64)
            if tau_app.shape != (n,):
                raise ValueError(f"applied_torques: expected shape ({n},) or a dict, got {tau_app.shape}")
        self.applied = jnp.asarray(tau_app)
        self.f_ext = check_f_ext(model, f_ext)

    # ------------------------------------------------------------------ static index helpers
    @property
    def _indep(self):
        return np.asarray(self.independent, dtype=int)

    @property
    def _dep(self):
        return np.asarray(self.dependent, dtype=int)

    @property
    def _rows(self):
        return np.asarray(self.rows, dtype=int)

    @property
    def _act(self):
        return np.asarray(self.actuated_joints, dtype=int)

    def _assemble(self, qa: Array, qp: Array) -> Array:
        n = self.model.n
        return jnp.zeros(n, qa.dtype).at[self._indep].set(qa).at[self._dep].set(qp)

    # ------------------------------------------------------------------ protocol
    @property
    def num_coordinates(self) -> int:
        return len(self.independent)

    @property
    def num_torques(self) -> int:
        return len(self.actuated_joints)

    @property
    def torque_names(self) -> tuple[str, ...]:
        return tuple(self.model.joint_names[j] for j in self.actuated_joints)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(self.model.joint_names[j] for j in self.independent)

    @property
    def coordinate_range(self) -> Array:
        return self.model.joint_range[self._indep]

    def dependent_positions(self, qa: Array) -> Array:
        """q_p(q_a) by Newton from the reference; differentiable (implicit function theorem)."""
        leaves, static = jax.tree_util.tree_flatten(self)
        return _dependent_positions(static, leaves, qa)

    def _kinematics(self, qa, qda, qdda):
        """Full (q, qd, qdd), the selected J and its blocks, H and S."""
        qp = self.dependent_positions(qa)
        q = self._assemble(qa, qp)
        J = constraint_jacobian(self.model, q)[self._rows]
        Jp, Ja = J[:, self._dep], J[:, self._indep]
        H = -jnp.linalg.solve(Jp, Ja)
        na = len(self.independent)
        S = jnp.zeros((self.model.n, na), qa.dtype).at[self._indep].set(jnp.eye(na, dtype=qa.dtype))
        S = S.at[self._dep].set(H)
        qd = S @ qda
        w = constraint_jacobian_derivative(self.model, q, qd)[self._rows] @ qd  # Jdot qd
        qdd = S @ qdda + jnp.zeros_like(q).at[self._dep].set(-jnp.linalg.solve(Jp, w))
        return q, qd, qdd, J, Jp, S

    def full_state(self, qa, qda, qdda):
        """All joints' (q, qd, qdd) and the closure status (int32, :class:`ClosureStatus`):
        q_p by Newton, qd_p = H qd_a, qdd_p = -J_p^-1 (J_a qdd_a + Jdot qd)."""
        q, qd, qdd, J, Jp, _ = self._kinematics(qa, qda, qdda)
        return q, qd, qdd, self._status(q, Jp)

    def _status(self, q, Jp):
        h = jnp.max(jnp.abs(closure_residual(self.model, q)[self._rows]))
        smin = jnp.linalg.svd(Jp, compute_uv=False)[-1]
        st = jnp.where(jnp.isfinite(h) & jnp.isfinite(smin), ClosureStatus.OK, ClosureStatus.NON_FINITE)
        st = jnp.where((st == 0) & ~(h <= self.closure_tol), ClosureStatus.NOT_CONVERGED, st)
        st = jnp.where((st == 0) & (smin < self.singular_tol), ClosureStatus.SINGULAR, st)
        return st.astype(jnp.int32)

    def sample_status(self, qa, qda, qdda):
        """Closure status per sample: (N,) int32 for a batch (N, na), a scalar for one state."""
        if jnp.ndim(qa) == 2:
            return jax.vmap(self.sample_status)(qa, qda, qdda)
        return self.full_state(qa, qda, qdda)[3]

    def closure_status(self, qa, qda, qdda):
        """The WORST (largest) closure status over a batch of samples (N, na), a scalar int32
        (0 iff every sample closed with a non-singular J_p); one state (na,) gives its own.
        Scalar so that a solver can fold it into its scalar status; per-sample codes:
        :meth:`sample_status`."""
        return jnp.max(self.sample_status(qa, qda, qdda))

    def singular_values(self, qa):
        """Singular values of J_p at q_a (largest first): the distance to an actuator singularity."""
        q = self._assemble(qa, self.dependent_positions(qa))
        J = constraint_jacobian(self.model, q)[self._rows]
        return jnp.linalg.svd(J[:, self._dep], compute_uv=False)

    # ------------------------------------------------------------------ torques
    def _projection(self, S):
        """P (m, n) with tau_A = P (tau_red - tau_applied): P = T S^T, T = W^-1 S_A M^-1,
        M = S_A^T W^-1 S_A (eqs. [40]-[46]); also returns T, M for the derivatives."""
        SA = S[self._act]
        Wi = self.weight_inv
        M = SA.T @ Wi @ SA
        T = Wi @ SA @ jnp.linalg.inv(M)
        return T @ S.T, T, M

    def _projection_jet(self, S: list) -> list:
        """Jet of P (see :func:`constraint_jacobian_jet`) from a jet of S: the Leibniz rule through
        P = T S^T, T = W^-1 S_A M^-1, M = S_A^T W^-1 S_A ([64]-[73])."""
        WiSA = [self.weight_inv @ X[self._act] for X in S]
        Mi = _jet_inv(_jet_mul([X[self._act].T for X in S], WiSA))
        return _jet_mul(_jet_mul(WiSA, Mi), [X.T for X in S])

    def _reduced(self, q, qd, qdd):
        return inverse_dynamics(self.model, q, qd, qdd, self.f_ext) - self.applied

    def _guard(self, q, Jp, *arrays):
        """NaN where the closure failed (status != 0), so a cost evaluated there is not finite
        and a line search backs off instead of accepting a point off the constraint manifold."""
        ok = self._status(q, Jp) == ClosureStatus.OK
        return tuple(jnp.where(ok, a, jnp.nan) for a in arrays)

    def torques(self, qa, qd_a, qdd_a):
        """Actuator torques tau_A (m,) (model.actuated order) at the independent joints' state;
        NaN where the closure failed (see :meth:`full_state` for the status)."""
        q, qd, qdd, _, Jp, S = self._kinematics(qa, qd_a, qdd_a)
        P, _, _ = self._projection(S)
        return self._guard(q, Jp, P @ self._reduced(q, qd, qdd))[0]

    def effort(self, qa, qd_a, qdd_a):
        """b^T (S_A^T W^-1 S_A)^-1 b = tau_A^T W tau_A, the minimum weighted effort."""
        q, qd, qdd, _, _, S = self._kinematics(qa, qd_a, qdd_a)
        b = S.T @ self._reduced(q, qd, qdd)
        _, _, M = self._projection(S)
        return b @ jnp.linalg.solve(M, b)

    def constraint_forces(self, qa, qd_a, qdd_a):
        """lambda with tau_red - tau_applied = E_A tau_A + J^T lambda (J: selected rows);
        lambda = J_p^-T (tau_red - tau_applied - E_A tau_A)_p ([37])."""
        q, qd, qdd, J, Jp, S = self._kinematics(qa, qd_a, qdd_a)
        P, _, _ = self._projection(S)
        r = self._reduced(q, qd, qdd)
        resid = r.at[self._act].add(-(P @ r))
        return jnp.linalg.solve(Jp.T, resid[self._dep])

    # ------------------------------------------------------------------ derivatives
    def _x_full(self, xa):
        na = len(self.independent)
        q, qd, qdd, *_ = self._kinematics(xa[:na], xa[na : 2 * na], xa[2 * na :])
        return jnp.concatenate([q, qd, qdd])

    def _first_order_terms(self, qa, qda, qdda):
        """Everything the analytic first derivatives need; see :meth:`torques_and_jacobian`."""
        model, n, na = self.model, self.model.n, len(self.independent)
        dep, rows = self._dep, self._rows
        q, qd, qdd, J, Jp, S = self._kinematics(qa, qda, qdda)
        Jp_inv = jnp.linalg.inv(Jp)
        frames = _loop_list(model, q)
        jet = lambda *families: [X[..., rows, :] for X in _jacobian_jet(model, *frames, list(families))]
        j = jet(S.T, qd[None])  # u_i = dq / dq_a,i = S e_i; bits: 1 u_i, 2 qd
        dJ_u, dJ_qd, d2J_uqd = j[1][:, 0], j[2][0, 0], j[3][:, 0]  # (na, r, n), (r, n), (na, r, n)
        # dS_i = [0; -J_p^-1 dJ[u_i] S]
        dS = jnp.zeros((na, n, na), q.dtype).at[:, dep].set(-jnp.einsum("pr,irn,nk->ipk", Jp_inv, dJ_u, S))
        dqd_dqa = jnp.einsum("ink,k->ni", dS, qda)  # (n, na)
        # d qdd / d qd_a,i = [0; -J_p^-1 (dJ[u_i] qd + dJ[qd] u_i)]
        dqdd_dqda = jnp.zeros((n, na), q.dtype).at[dep].set(
            -Jp_inv @ (jnp.einsum("irn,n->ri", dJ_u, qd) + dJ_qd @ S)
        )
        # d qdd / d q_a,i (qdd_a fixed), from J qdd + dJ[qd] qd = 0 differentiated along u_i:
        dJ_dqd = jet(dqd_dqa.T)[1]  # (na, r, n): dJ[d qd / d q_a,i]
        rhs = (jnp.einsum("irn,n->ri", dJ_u, qdd) + jnp.einsum("irn,n->ri", d2J_uqd + dJ_dqd, qd)
               + dJ_qd @ dqd_dqa)
        dqdd_dq = jnp.zeros((n, na), q.dtype).at[dep].set(-Jp_inv @ rhs)
        Z = jnp.zeros((n, na), q.dtype)
        E = jnp.block([[S, Z, Z], [dqd_dqa, S, Z], [dqdd_dq, dqdd_dqda, S]])  # (3n, 3na)
        tau_red, D_red = _derivs.first_order(model, q, qd, qdd, self.f_ext)
        r = tau_red - self.applied
        P = self._projection(S)[0]
        dP = jax.vmap(lambda dS_i: self._projection_jet([S, dS_i])[1])(dS)  # (na, m, n)
        return dict(q=q, qd=qd, qdd=qdd, E=E, D_red=D_red, r=r, P=P, dP=dP, Jp=Jp, Jp_inv=Jp_inv,
                    S=S, dS=dS, frames=frames)

    def _kinematic_curvature(self, t: dict, g: Array, lam: Array) -> Array:
        """K[a, b] = g . d2x_full/dx_a dx_b + lam . (d2P/dx_a dx_b) r (3na, 3na), g = D_red^T nu.

        The second derivatives of x_full = (q, qd, qdd) along the independent coordinates come from
        the closure identities differentiated twice, each solved for its dependent rows (the
        independent rows of x_full are linear in x_a). With (q_a, qd_a, qdd_a) column a of E:
          h(q) = 0:                  J q_ab + dJ[q_a] q_b = 0
          J(q) qd = 0:               J qd_ab + (dJ[q_ab] + d2J[q_a, q_b]) qd + dJ[q_a] qd_b + dJ[q_b] qd_a = 0
          J(q) qdd + dJ[qd] qd = 0:  J qdd_ab + (d2J[q_a, q_b] + dJ[q_ab]) qdd + dJ[q_a] qdd_b
                 + dJ[q_b] qdd_a + (d3J[q_a, q_b, qd] + d2J[q_a, qd_b] + d2J[q_b, qd_a] + d2J[q_ab, qd]
                 + dJ[qd_ab]) qd + (d2J[q_a, qd] + dJ[qd_a]) qd_b + (d2J[q_b, qd] + dJ[qd_b]) qd_a
                 + dJ[qd] qd_ab = 0
          J S = 0:                   J d2S_ab + (d2J[q_a, q_b] + dJ[q_ab]) S + dJ[q_b] dS_a + dJ[q_a] dS_b = 0
        then d2P by the projection jet. Only q_a = s_i (i < na) is non-zero, so every D^m J needed is
        a contraction of the jet along the families (s_i), (e_l) (every joint l) and (qd), computed
        once (:func:`_jacobian_jet`)."""
        n, na = self.model.n, len(self.independent)
        q, qd, qdd, S, E, r, dS = t["q"], t["qd"], t["qdd"], t["S"], t["E"], t["r"], t["dS"]
        rows, dep, Jp_inv = self._rows, self._dep, t["Jp_inv"]
        jet = _jacobian_jet(self.model, *t["frames"], [S.T, jnp.eye(n, dtype=q.dtype), qd[None]])
        jet = [X[..., rows, :] for X in jet]  # bits: 1 s_i, 2 e_l, 4 qd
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
            x = jnp.zeros(rhs.shape[:-1] + (n,), q.dtype).at[..., dep].set(-rhs @ Jp_inv.T)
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
        d2P = jax.vmap(jax.vmap(lambda a, b, c: self._projection_jet([S, a, b, c])[3], (None, 0, 0)),
                       (0, None, 0))(dS, dS, d2S)
        return K.at[:na, :na].add(ein("m,ikmn,n->ik", lam, d2P, r))

    def torques_and_jacobian(self, qa, qda, qdda, derivatives: str = "analytic"):
        """(tau_A (m,), D (m, 3na)) with D = d tau_A / d(q_a, qd_a, qdd_a).

        analytic: D = P D_red E + [dP_i r]_i (q_a columns), E = d x_full / d x_a (block lower
        triangular, diagonal blocks S), D_red the tree's analytic first-order pass, dP from dS.
        autodiff: ``jax.jacfwd(lambda x: torques(*split(x)))(x_a)``."""
        if derivatives == "autodiff":
            na = len(self.independent)
            f = lambda x: self.torques(x[:na], x[na : 2 * na], x[2 * na :])
            x = jnp.concatenate([qa, qda, qdda])
            return f(x), jax.jacfwd(f)(x)
        if derivatives != "analytic":
            raise ValueError(f"derivatives: expected 'analytic' or 'autodiff', got {derivatives!r}")
        t = self._first_order_terms(qa, qda, qdda)
        tau = t["P"] @ t["r"]
        D = t["P"] @ t["D_red"] @ t["E"]
        D = D.at[:, : len(self.independent)].add(jnp.einsum("imn,n->mi", t["dP"], t["r"]))
        return self._guard(t["q"], t["Jp"], tau, D)

    def contracted_hessian(self, qa, qda, qdda, lam, derivatives: str = "analytic"):
        """lam^T d2 tau_A / dx_a2 (3na, 3na).

        autodiff: ``jax.hessian(lambda x: lam @ torques(*split(x)))(x_a)``.
        analytic: with nu = P^T lam (n,) and E = d x_full / d x_a,
          H = E^T C E + [Jnu^T D_red E + (.)^T] + K,  C = nu . d2tau_red/dx2 (the tree's analytic
          contracted pass), Jnu = d nu / dx_a (from dP), and K the kinematic curvature
          (D_red^T nu) . d2x_full/dx_a2 + lam . (d2P/dx_a2) r (:meth:`_kinematic_curvature`).
        """
        na = len(self.independent)
        x = jnp.concatenate([qa, qda, qdda])
        if derivatives == "autodiff":
            return jax.hessian(lambda x: lam @ self.torques(x[:na], x[na : 2 * na], x[2 * na :]))(x)
        if derivatives != "analytic":
            raise ValueError(f"derivatives: expected 'analytic' or 'autodiff', got {derivatives!r}")
        t = self._first_order_terms(qa, qda, qdda)
        nu = t["P"].T @ lam
        C = _derivs.inverse_dynamics_contracted_hessian(
            self.model, t["q"], t["qd"], t["qdd"], nu, self.f_ext
        )
        E, D_red = t["E"], t["D_red"]
        Jnu = jnp.zeros((self.model.n, 3 * na), x.dtype).at[:, :na].set(jnp.einsum("imn,m->ni", t["dP"], lam))
        cross = Jnu.T @ (D_red @ E)
        H = E.T @ C @ E + cross + cross.T + self._kinematic_curvature(t, D_red.T @ nu, lam)
        return self._guard(t["q"], t["Jp"], 0.5 * (H + H.T))[0]
