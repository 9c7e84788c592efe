"""Loop-closure kinematics: residuals, constraint Jacobians and their mixed derivatives of any
order, and the build-time row selection (docs/closed_chains.md §1, §2, §5; paper eqs. [26]-[28]
and Appendix [79]-[86]).

A loop's residual h is zero when frame A on ``link_a`` coincides with frame B on ``link_b``;
its Jacobian is J = Ad_{T_wA^-1} (J^s_B - J^s_A) with J^s the space Jacobian. Every function is
written for one state; batch with ``jax.vmap``.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from . import lie
from .dynamics import ancestor_mask, link_poses, space_frames
from .model import LoopClosure, Model

__all__ = [
    "closure_residual",
    "constraint_jacobian",
    "constraint_jacobian_derivative",
    "constraint_jacobian_jet",
    "constraint_jacobian_second_derivative",
    "select_rows",
]


def _path_mask(model: Model, link: int) -> np.ndarray:
    """1 on the joints from the world to ``link`` (a row of the ancestor mask; none for the world)."""
    return ancestor_mask(model)[link] if link >= 0 else np.zeros(model.n)


def _loop_frame(T: Array, link: int, offset: Array) -> Array:
    return offset if link < 0 else T[link] @ offset


@jax.jit
def closure_residual(model: Model, q: ArrayLike) -> Array:
    """All loops' residuals stacked (before row selection): 6 rows (w, v) per weld, 3 per connect.

    weld: log(T_wA^-1 T_wB); connect: R_wA^T (p_wB - p_wA), the translation of T_wA^-1 T_wB.
    """
    T = link_poses(model, jnp.asarray(q))
    return jnp.concatenate([_loop_residual(T, loop) for loop in model.loops])


def _loop_residual(T: Array, loop: LoopClosure) -> Array:
    """One loop's residual from the link poses T (see :func:`closure_residual`)."""
    TA = _loop_frame(T, loop.link_a, loop.frame_a)
    TB = _loop_frame(T, loop.link_b, loop.frame_b)
    if loop.kind == "weld":
        return lie.log(lie.inverse(TA) @ TB)
    return TA[:3, :3].T @ (TB[:3, 3] - TA[:3, 3])


class LoopFrame(NamedTuple):
    """One loop's terms shared by J and its derivatives."""

    inA: Array  # (n,) 1 on the joints of the path from the world to link A
    sigma: Array  # (n,) path(B) - path(A): the common path cancels
    Y: Array  # (6, 6) Ad_{T_wA^-1}
    dJs: Array  # (6, n) J^s_B - J^s_A, column j = sigma_j Js_j
    rows: np.ndarray  # the loop's residual rows (static)


def _loop_frame_terms(model: Model, T: Array, Js: Array, loop: LoopClosure) -> LoopFrame:
    inA = jnp.asarray(_path_mask(model, loop.link_a))
    sigma = jnp.asarray(_path_mask(model, loop.link_b)) - inA
    Y = lie.Ad_inv(_loop_frame(T, loop.link_a, loop.frame_a))
    return LoopFrame(inA, sigma, Y, (Js * sigma[:, None]).T, np.asarray(loop.rows))


def loop_frames(model: Model, q: Array) -> tuple[Array, list[LoopFrame]]:
    """The space Jacobian columns Js (n, 6) and every loop's :class:`LoopFrame` at q."""
    T, Js = space_frames(model, q)
    return Js, [_loop_frame_terms(model, T, Js, loop) for loop in model.loops]


@jax.jit
def residual_and_jacobian(model: Model, q: Array) -> tuple[Array, Array]:
    """(closure_residual, constraint_jacobian) from one forward-kinematics pass."""
    T, Js = space_frames(model, q)
    h = [_loop_residual(T, loop) for loop in model.loops]
    J = [(L.Y @ L.dJs)[L.rows] for L in (_loop_frame_terms(model, T, Js, lp) for lp in model.loops)]
    return jnp.concatenate(h), jnp.concatenate(J)


@jax.jit
def constraint_jacobian(model: Model, q: ArrayLike) -> Array:
    """J(q) (rows, n), all rows of all loops: J = Ad_{T_wA^-1} (J^s_B - J^s_A) per loop ([26]-[28])."""
    _, loops = loop_frames(model, jnp.asarray(q))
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


def jet_mul(A: list, B: list, mul=jnp.matmul) -> list:
    """Jet of A B (Leibniz over subsets)."""
    return [sum(mul(A[T], B[S ^ T]) for T in _submasks(S)) for S in range(len(A))]


def jet_inv(A: list) -> list:
    """Jet of A^-1: from D_S (A X) = 0, X_S = -X_0 sum_{T subset S, T != 0} A_T X_{S-T}."""
    X = [jnp.linalg.inv(A[0])]
    for S in range(1, len(A)):
        X.append(-X[0] @ sum(A[T] @ X[S ^ T] for T in _submasks(S) if T))
    return X


@jax.jit
def constraint_jacobian_jet(model: Model, q: ArrayLike, directions: ArrayLike) -> Array:
    """All mixed directional derivatives of J along subsets of ``directions`` (m, n):
    (2^m, rows, n), entry S (a bitmask over the directions) = D^|S| J [u_i, i in S]; entry 0 = J.

    From the two first-order identities of the Appendix ([79]-[86]), applied recursively:
    D_u Js_j = [Vp_j(u), Js_j] with Vp_j(u) = sum_{k strict ancestor of j} u_k Js_k (linear in
    Js, so D_T Vp_j(u) = sum_k u_k D_T Js_k), and D_u Y = -Y ad_{V_A(u)} for Y = Ad_{T_wA^-1},
    V_A(u) = sum_{k in path(A)} u_k Js_k; then J = Y (J^s_B - J^s_A) by the Leibniz rule."""
    U = jnp.atleast_2d(jnp.asarray(directions))
    jet = jacobian_jet(model, *loop_frames(model, jnp.asarray(q)), [u[None] for u in U])
    return jnp.stack([d.reshape(d.shape[-2:]) for d in jet])


def jacobian_jet(model: Model, Js: Array, loops: list, families: list) -> list:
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
        D.append(sum(lie.bracket(jnp.einsum("jk,...kc->...jc", strict, D[T] * u), D[rest ^ T])
                     for T in _submasks(rest)))
    out = []
    for L in loops:
        Y = [L.Y]
        for S in range(1, 2**m):
            i = (S & -S).bit_length() - 1
            rest, w = S ^ (1 << i), (U[i] * L.inA)[..., None]
            Y.append(-sum(Y[T] @ lie.ad((D[rest ^ T] * w).sum(-2)) for T in _submasks(rest)))
        dJs = [jnp.swapaxes(d * L.sigma[:, None], -1, -2) for d in D]  # (..., 6, n)
        out.append([X[..., L.rows, :] for X in jet_mul(Y, dJs)])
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
    import scipy.linalg  # build time only: not imported with lie_opt

    _, R, piv = scipy.linalg.qr(J[:, dep].T, pivoting=True)
    diag = np.abs(np.diag(R))[: len(dep)]
    if diag.size < len(dep) or diag[-1] <= rank_tol * max(diag[0], 1.0):
        raise ValueError(
            "independent: the dependent joints' constraint Jacobian J_p is singular at the "
            "reference configuration (an actuator singularity there); choose other independent "
            "joints or pass another `reference`"
        )
    return tuple(sorted(int(p) for p in piv[: len(dep)]))


