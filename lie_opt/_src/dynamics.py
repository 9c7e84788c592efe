"""Recursive Newton-Euler inverse dynamics on SE(3), and what follows from it (docs/dynamics.md
§2-§3; paper eqs. [21]-[25]): mass matrix, bias and gravity torques, forward dynamics,
forward kinematics. Every function is written for one state; batch with ``jax.vmap``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from . import lie
from .tree import backward_walk, forward_walk, uses_scan
from .checks import check_f_ext, check_state
from .model import Model

__all__ = [
    "inverse_dynamics",
    "mass_matrix",
    "bias_torques",
    "gravity_torques",
    "forward_dynamics",
    "link_poses",
    "body_poses",
]


class ForwardPass(NamedTuple):
    """Per-link quantities of the forward recursion, each with leading axis n."""

    X: JointAdjoints  # Ad_{T_i^-1}: parent-frame twists -> frame i
    V: Array  # (n, 6) body twist of link i
    A: Array  # (n, 6) body acceleration of link i (gravity included as a base acceleration)


def _exp_coefficients(model: Model, q: Array) -> tuple[Array, Array]:
    """(s, c), each (n,), with exp([S_i] q_i) = 1 + s_i [S_i] + c_i [S_i]^2 for every joint:
    (sin q, 1 - cos q) for a revolute screw without pitch ([S]^3 = -[S]), (q, 0) for a
    prismatic one ([S]^2 = 0), the screws ``Model.build`` accepts; docs/dynamics.md §1."""
    revolute = np.array([k == "revolute" for k in model.joint_kinds])
    s = jnp.where(revolute, jnp.sin(q), q)
    c = jnp.where(revolute, 2.0 * jnp.sin(0.5 * q) ** 2, jnp.zeros_like(q))  # 1 - cos q
    return s, c


@jax.jit
def joint_transforms(model: Model, q: Array) -> Array:
    """T_parent_i(q_i) = M_i exp([S_i] q_i) = M_i + s_i M_i [S_i] + c_i M_i [S_i]^2 for every
    link (eq. [21]; s, c from :func:`_exp_coefficients`, exact for the screws ``Model.build``
    accepts: unit axis and no pitch, or a unit slide).

    Args:
      q: (n,) joint positions.
    Returns:
      (n, 4, 4) joint transforms, link i's coordinates to its parent's.
    """
    S = lie.twist_hat(model.screws)
    MS = model.home @ S
    s, c = _exp_coefficients(model, q)
    return model.home + s[:, None, None] * MS + c[:, None, None] * (MS @ S)


class JointAdjoints(NamedTuple):
    """The joint adjoints X_i in the form the model's walk applies them (:func:`apply_adjoint`):
    an unrolled walk gets the matrices ``X`` (n, 6, 6); a scanned walk the stacked constants
    ``W`` = [X0; X1; X2] and ``WT`` = [X0^T; X1^T; X2^T] (n, 18, 6) with ``s``, ``c`` (n,), one
    product of a constant matrix per step and no per-state matrix sliced (docs/dynamics.md §1;
    on a CPU 1.1-1.3x faster at n = 28, 1.4-1.5x at n = 64: benchmarks/results/adjoint_forms_cpu/).
    The fields the form does not use are None."""

    X: Array | None = None
    W: Array | None = None
    WT: Array | None = None
    s: Array | None = None
    c: Array | None = None


def _adjoint_terms(model: Model) -> tuple[Array, Array, Array]:
    """(X0, X1, X2), each (n, 6, 6): X_i = X0_i - s_i X1_i + c_i X2_i with X0 = Ad_{M_i^-1},
    X1 = ad_{S_i} X0, X2 = ad_{S_i} X1 (constants of the model)."""
    X0 = lie.Ad_inv(model.home)
    X1 = lie.ad(model.screws) @ X0
    return X0, X1, lie.ad(model.screws) @ X1


def joint_adjoints(model: Model, q: Array) -> Array:
    """X_i = Ad_{T_parent_i(q_i)^-1} = exp(-q_i ad_{S_i}) Ad_{M_i^-1}
    = (1 - s_i ad_{S_i} + c_i ad_{S_i}^2) Ad_{M_i^-1} for every link (eq. [21]; ad_S^3 = -ad_S
    for a revolute screw without pitch, ad_S^2 = 0 for a prismatic one).

    Args:
      q: (n,) joint positions.
    Returns:
      (n, 6, 6) adjoints, parent twists to link i's coordinates.
    """
    X0, X1, X2 = _adjoint_terms(model)
    s, c = _exp_coefficients(model, q)
    return X0 - s[:, None, None] * X1 + c[:, None, None] * X2


def walk_adjoints(model: Model, q: Array) -> JointAdjoints:
    """The joint adjoints in the form of the model's walk.

    Args:
      q: (n,) joint positions.
    Returns:
      :class:`JointAdjoints`, per link.
    """
    if not uses_scan(model):
        return JointAdjoints(X=joint_adjoints(model, q))
    X0, X1, X2 = _adjoint_terms(model)
    s, c = _exp_coefficients(model, q)
    transposed = [jnp.swapaxes(m, -1, -2) for m in (X0, X1, X2)]
    return JointAdjoints(W=jnp.concatenate([X0, X1, X2], -2), WT=jnp.concatenate(transposed, -2),
                         s=s, c=c)


def apply_adjoint(X_i: JointAdjoints, v: Array, transpose: bool = False) -> Array:
    """X_i v, or X_i^T v with ``transpose``, for one link (eq. [22] and [24]).

    Args:
      X_i: one link's slice of :class:`JointAdjoints`.
      v: (6,) a parent's twist, or with ``transpose`` a child's wrench.
    Returns:
      (6,) the twist in link i's frame, or the wrench in its parent's.
    """
    if X_i.X is not None:
        return (X_i.X.T if transpose else X_i.X) @ v
    Y = (X_i.WT if transpose else X_i.W) @ v
    return Y[:6] - X_i.s * Y[6:12] + X_i.c * Y[12:]


def _forward_pass(model: Model, q: Array, qd: Array, qdd: Array) -> ForwardPass:
    """V_i = X_i V_p + S_i qd_i;  Vdot_i = X_i Vdot_p + ad_{V_i} S_i qd_i + S_i qdd_i  ([22]-[23])."""
    X = walk_adjoints(model, q)
    dtype = jnp.result_type(*[a for a in X if a is not None])
    base = (jnp.zeros(6, dtype), jnp.concatenate([jnp.zeros(3, dtype), -model.gravity.astype(dtype)]))

    def step(parent, x):
        V_p, A_p = parent
        X_i, S_i, qd_i, qdd_i = x
        V = apply_adjoint(X_i, V_p) + S_i * qd_i
        A = apply_adjoint(X_i, A_p) + lie.bracket(V, S_i) * qd_i + S_i * qdd_i
        return V, A

    V, A = forward_walk(model, step, base, (X._replace(WT=None), model.screws, qd, qdd))
    return ForwardPass(X, V, A)


def _body_wrenches(model: Model, fp: ForwardPass, f_ext: Array | None) -> Array:
    """Net wrench each link needs for its own motion: G_i Vdot_i - ad*_{V_i} G_i V_i - F_ext,i."""
    GV = jnp.einsum("nij,nj->ni", model.inertias, fp.V)
    f = jnp.einsum("nij,nj->ni", model.inertias, fp.A) - lie.ad_dual_apply(fp.V, GV)
    return f if f_ext is None else f - f_ext


def _backward_pass(model: Model, X: JointAdjoints, f: Array) -> Array:
    """F_i = sum_c Ad*_{T_c^-1} F_c + f_i (eq. [24]); returns the wrenches F (n, 6)."""

    def step(from_children, x):
        X_i, f_i = x
        F = from_children + f_i
        return F, apply_adjoint(X_i, F, transpose=True)

    return backward_walk(model, step, jnp.zeros(6, f.dtype), (X._replace(W=None), f))


def inverse_dynamics(
    model: Model, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, f_ext: ArrayLike | None = None
) -> Array:
    """Joint torques tau (n,) = RNEA(q, qd, qdd) (eqs. [21]-[25]).

    Args:
      q, qd, qdd: (n,) joint positions, velocities, accelerations (MuJoCo's qpos meaning).
      f_ext: optional (n, 6) wrenches (m, f) applied by the environment ON each link, in that
        link's frame.
    Closed-chain models are treated as their spanning tree (the reduced system); see
    :mod:`lie_opt.closed` for actuator torques of closed chains.
    """
    q, qd, qdd = check_state(model, q=q, qd=qd, qdd=qdd)
    f_ext = check_f_ext(model, f_ext)
    fp = _forward_pass(model, q, qd, qdd)
    F = _backward_pass(model, fp.X, _body_wrenches(model, fp, f_ext))
    return jnp.einsum("ni,ni->n", model.screws, F) + joint_space_terms(model, q, qd, qdd)


def joint_space_terms(model: Model, q: Array, qd: Array, qdd: Array) -> Array:
    """Armature, damping and spring torques, as MuJoCo adds them to its inverse dynamics."""
    return (
        model.armature * qdd + model.damping * qd + model.stiffness * (q - model.springref)
    )


def gravity_torques(model: Model, q: ArrayLike) -> Array:
    """tau_g(q) = RNEA(q, 0, 0): torques that hold the model still against gravity (and the
    joint springs, stiffness (q - springref))."""
    z = jnp.zeros_like(jnp.asarray(q))
    return inverse_dynamics(model, q, z, z)


def bias_torques(model: Model, q: ArrayLike, qd: ArrayLike) -> Array:
    """c(q, qd) = RNEA(q, qd, 0): Coriolis, centrifugal, gravity, damping and spring torques."""
    return inverse_dynamics(model, q, qd, jnp.zeros_like(jnp.asarray(qd)))


def mass_matrix(model: Model, q: ArrayLike) -> Array:
    """Joint-space mass matrix M(q) (n, n): column j is RNEA(q, 0, e_j) without gravity."""
    q = jnp.asarray(q)
    still = model.replace(
        gravity=jnp.zeros_like(model.gravity),
        damping=jnp.zeros_like(model.damping),
        stiffness=jnp.zeros_like(model.stiffness),
    )
    z = jnp.zeros_like(q)
    M = jax.vmap(lambda e: inverse_dynamics(still, q, z, e))(jnp.eye(model.n, dtype=q.dtype))
    return 0.5 * (M + M.T)


def forward_dynamics(
    model: Model, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, f_ext: ArrayLike | None = None
) -> Array:
    """qdd = M(q)^-1 (tau - c(q, qd)) (Cholesky solve): the inverse of :func:`inverse_dynamics`."""
    q, qd, tau = check_state(model, q=q, qd=qd, tau=tau)
    c = inverse_dynamics(model, q, qd, jnp.zeros_like(qd), f_ext)
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(mass_matrix(model, q)), tau - c)


@jax.jit
def link_poses(model: Model, q: ArrayLike) -> Array:
    """World poses T_world_i of every link, (n, 4, 4)."""
    (q,) = check_state(model, q=q)
    T = joint_transforms(model, q)
    eye = jnp.eye(4, dtype=T.dtype)
    return forward_walk(model, lie.compose, eye, T)


def ancestor_mask(model: Model) -> np.ndarray:
    """anc[j, k] = 1 iff joint k is on the path from the world to link j (j included), (n, n);
    static (topology only). Row j selects j's ancestors, column k selects k's subtree."""
    anc = np.zeros((model.n, model.n))
    for j in range(model.n):
        anc[j, list(model.ancestors(j))] = 1.0
    return anc


@jax.jit
def space_frames(model: Model, q: ArrayLike) -> tuple[Array, Array]:
    """World poses T_i (n, 4, 4) and the joint screws in world coordinates S^s_i = Ad_{T_i} S_i
    (n, 6): the columns of the space Jacobian (eq. [21]; exp(S q) commutes with S)."""
    T = link_poses(model, q)
    return T, lie.Ad_apply(T, model.screws)


def body_poses(model: Model, q: ArrayLike) -> Array:
    """World poses of every source body (e.g. each MuJoCo body, world included), (nbody, 4, 4)."""
    T = link_poses(model, q)
    T = jnp.concatenate([T, jnp.eye(4, dtype=T.dtype)[None]])  # slot -1: the world
    return T[jnp.asarray(model.body_link)] @ model.body_offset
