"""Exact recursive first and second derivatives of the joint torques (docs/dynamics.md §4-§7;
paper eqs. [47]-[60]).

Every function is written for one state and is pure, jittable and vmappable; batch with
``jax.vmap``. The parameters are x = concat(q, qd, qdd), 3n of them, in that order:
column (or axis) k < n is q_k, n <= k < 2n is qd_{k-n}, 2n <= k is qdd_{k-2n}.

Shapes and axis order:
  * first derivatives: ``dtau_dx[i, a] = d tau_i / d x_a``, (n, 3n);
  * second derivatives: ``d2tau_dx2[i, a, b] = d^2 tau_i / d x_a d x_b``, (n, 3n, 3n);
  * contracted Hessian: ``H[a, b] = sum_i lam_i d^2 tau_i / d x_a d x_b``, (3n, 3n).

First derivatives (:func:`first_order`) and the contracted Hessian are taken in world
coordinates, where every quantity of joint k's subtree moves rigidly with q_k: per-link 6 x 6
terms, subtree sums and (n x n) contractions, no per-link derivative carries (docs/dynamics.md
§4, §6). The full second-order tensor extends the body-frame recursion of eqs. [53]-[56]:
primed per-link quantities are carried as matrices with one column per parameter, V' (6, 2n)
(twists do not depend on qdd), Vdot' and F' (6, 3n). Each walk carries ONE 6 x W matrix per
link (values and derivatives side by side), so a link costs one product with its 6 x 6 adjoint.
Each joint's own parameters enter as single columns (or rows): a select on the column index,
fused by XLA into one elementwise pass, or an in-place ``dynamic_update_slice`` (``_add``),
never a matrix product with one-hot vectors. The adjoints X_i are computed once
(``_kinematics``). Every pass has an autodiff twin in :mod:`lie_opt.autodiff`; the tests
compare the two.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array, lax
from jax.typing import ArrayLike

from . import autodiff, lie
from .tree import backward_walk, forward_walk
from .checks import check_f_ext, check_state
from .dynamics import ancestor_mask, joint_adjoints, joint_space_terms, space_frames
from .interface import check_derivatives
from .model import Model

__all__ = [
    "first_order",
    "inverse_dynamics_derivatives",
    "inverse_dynamics_second_derivatives",
    "inverse_dynamics_contracted_hessian",
]

# ----------------------------------------------------------------------------- small helpers
def _get(M: Array, j, axis: int) -> Array:
    """Slice j of M along ``axis`` (j a Python/NumPy int in unrolled walks, traced under scan)."""
    return lax.dynamic_index_in_dim(M, j, axis, keepdims=False)


def _add(M: Array, j, v: Array, axis: int = 1) -> Array:
    """M with v added to slice j along ``axis``: an in-place one-column (or one-row) update."""
    return lax.dynamic_update_index_in_dim(M, _get(M, j, axis) + v, j, axis)


def _pad_cols(M: Array, width: int) -> Array:
    """Zero-pad the last axis of M to ``width`` columns (2n-wide twist derivatives -> 3n)."""
    return jnp.pad(M, [(0, 0)] * (M.ndim - 1) + [(0, width - M.shape[-1])])


def _bar(w: Array) -> Array:
    """bar(w) = [[hat(m), hat(f)], [hat(f), 0]] for a wrench w = (m, f), (..., 6) -> (..., 6, 6),
    so that ad*_x w = bar(w) x for every twist x (and bar(w)^T = -bar(w))."""
    m, f = lie.hat(w[..., :3]), lie.hat(w[..., 3:])
    return jnp.concatenate(
        [jnp.concatenate([m, f], -1), jnp.concatenate([f, jnp.zeros_like(f)], -1)], -2
    )


def _ad_dual_pairs(x: Array, w: Array) -> Array:
    """ad*_{x_a} w_b for every link and column pair: x (n, 6, Da), w (n, 6, Db) -> (n, 6, Da, Db).

    ad*_x w = (m x xw + f x xv, f x xw) for x = (xw, xv), w = (m, f); written with cross products
    so the cost is O(Da Db) per link, not 6 x 6 x 6 x Da x Db.
    """
    xw, xv = x[:, :3, :, None], x[:, 3:, :, None]
    m, f = w[:, :3, None, :], w[:, 3:, None, :]
    return jnp.concatenate(
        [lie.cross(m, xw, axis=1) + lie.cross(f, xv, axis=1), lie.cross(f, xw, axis=1)], 1
    )


def _local_terms(M: Array, j, r: Array, d: Array | None = None) -> Array:
    """M (6, D, D) plus a joint's local second-order terms: r (6, D) added to row j and to
    column j (the q_j^a and q_j^b terms of eqs. [57]-[59]) and d (6,) to entry (j, j), in one
    fused elementwise pass."""
    e = (np if isinstance(j, (int, np.integer)) else jnp).arange(M.shape[-1]) == j
    out = M + jnp.where(e[None, :, None], r[:, None, :], 0.0)
    out = out + jnp.where(e[None, None, :], r[:, :, None], 0.0)
    if d is not None:
        out = out + jnp.where((e[:, None] & e[None, :])[None], d[:, None, None], 0.0)
    return out


def _mv(M: Array, v: Array) -> Array:
    """Per-link matrix-vector products: (n, 6, 6) x (n, 6) -> (n, 6)."""
    return jnp.einsum("nij,nj->ni", M, v)


def _outer_sum(A: Array, B: Array) -> Array:
    """A B^T for (..., r, k) and (..., c, k) as k broadcast products, (..., r, c). Under vmap
    XLA's CPU emitter runs these tiny batched dot_generals several times slower than the one
    fused elementwise loop this becomes."""
    return lie.small_matmul(A, jnp.swapaxes(B, -1, -2))


# Up to this many links the subtree sums are additions from the leaves up (at n = 7 on a CPU
# they halve the first derivatives' time once the other products are elementwise); beyond,
# one product with the ancestor mask runs and compiles faster (n = 28;
# benchmarks/results/passes_cpu/).
SUBTREE_ADDITIONS_MAX_LINKS = 16


def _subtree_sums(model: Model, *xs: Array) -> Array | tuple[Array, ...]:
    """sum of each x over each link's subtree (the link and its descendants), (n, ...) ->
    (n, ...): ``einsum("ij,i...->j...", ancestor_mask(model), x)``, up to
    SUBTREE_ADDITIONS_MAX_LINKS links as n - 1 additions from the leaves up (links are in
    topological order). Several arrays are summed side by side, as one (n, k) array."""
    flat = jnp.concatenate([x.reshape(model.n, -1) for x in xs], 1)
    if model.n > SUBTREE_ADDITIONS_MAX_LINKS:
        out = ancestor_mask(model).T @ flat
    else:
        acc = [flat[i] for i in range(model.n)]
        for i in reversed(range(1, model.n)):
            p = model.parents[i]
            if p >= 0:
                acc[p] = acc[p] + acc[i]
        out = jnp.stack(acc)
    sizes = np.cumsum([x[0].size for x in xs])[:-1]
    parts = tuple(y.reshape(x.shape) for x, y in zip(xs, jnp.split(out, sizes, 1)))
    return parts if len(xs) > 1 else parts[0]


# ----------------------------------------------------------------------------- first order
def _kinematics(model: Model, q: Array) -> tuple[Array, Array]:
    """X_i = Ad_{T_i^-1} (the closed-form exponential, computed once) and ad_{S_i}, both
    (n, 6, 6)."""
    return joint_adjoints(model, q), lie.ad(model.screws)


def _own_column_mask(n: int, width: int) -> np.ndarray:
    """(n, width) ones, with zeros where column k is one of link j's own parameters (q_j, qd_j,
    qdd_j): X_j (.)_p' is zero there, the parent not depending on joint j."""
    mask = np.ones((n, 3 * n))
    j = np.arange(n)
    mask[j, j] = mask[j, n + j] = mask[j, 2 * n + j] = 0.0
    return mask[:, :width]


class _Jet(NamedTuple):
    """Per-link values and first derivatives from :func:`_forward_pass` (leading axis n)."""

    V: Array  # (n, 6)        V_i
    A: Array  # (n, 6)        Vdot_i (gravity included as a base acceleration)
    dV: Array  # (n, 6, 2n)   V_i' (q, qd columns)
    dA: Array  # (n, 6, 3n)   Vdot_i'
    f: Array  # (n, 6)        f_i = G_i Vdot_i - ad*_{V_i} G_i V_i - F_ext,i, link i's own wrench
    df: Array  # (n, 6, 3n)   f_i' = G_i Vdot_i' - ad*_{V_i'} G_i V_i - ad*_{V_i} G_i V_i'


def _forward_pass(
    model: Model,
    X: Array,
    adS: Array,
    qd: Array,
    qdd: Array,
    f_ext: Array | None,
) -> _Jet:
    """Forward recursion of V, Vdot and their derivatives (eqs. [53]-[54], docs/dynamics.md §5):

      V_i'    = X_i V_p' + ad_{V_i} S_i q_i' + S_i qd_i'
      Vdot_i' = X_i Vdot_p' - ad_{S_i}(X_i Vdot_p) q_i' + ad_{V_i'} S_i qd_i
                + ad_{V_i} S_i qd_i' + S_i qdd_i'

    with each link's own wrench f_i and f_i' = G_i Vdot_i' - C_i V_i' (C = bar(G V) + ad*_V G,
    from ad*_{V'} G V = bar(G V) V') formed in the same step. Vdot is linear in qdd with the
    coefficients of V in qd (the body Jacobian), so Vdot's qdd columns are V's qd columns and
    the carry is one (6, 4n + 2) matrix per link, columns [V, Vdot, V' (2n), Vdot' (q, qd)];
    XLA drops the stacked per-link outputs a caller does not use.
    """
    n = model.n
    oV, oA = 2, 2 + 2 * n
    width = oA + 2 * n
    base = jnp.zeros((6, width), X.dtype).at[3:, 1].set(-model.gravity.astype(X.dtype))
    c2 = np.arange(2 * n)

    def step(parent, x):
        Zp = parent[0]
        X_i, adSX_i, S, adS_i, G, fe, qd_i, qdd_i, i = x
        # X_i (.)_p for every column at once. The parent does not depend on joint i, so the
        # columns of q_i, qd_i, qdd_i are zero here; joint i's own terms go in below by selects
        # on the column index (elementwise, fused).
        Z = X_i @ Zp
        adS_XdV = adSX_i @ Zp[:, oV:oA]  # ad_S X V_p'
        V = Z[:, 0] + S * qd_i
        adVS = -adS_i @ V  # ad_V S
        XA = Z[:, 1]
        A = XA + adVS * qd_i + S * qdd_i
        own_q, own_qd = c2 == i, c2 == n + i
        dV = jnp.where(own_q, adVS[:, None], jnp.where(own_qd, S[:, None], Z[:, oV:oA]))
        adS_dV = jnp.where(own_q, (adS_i @ adVS)[:, None], adS_XdV)  # ad_S S = 0
        dA = Z[:, oA:] - qd_i * adS_dV + jnp.where(c2 == i, (-adS_i @ XA)[:, None], 0.0)
        dA = jnp.where(own_qd, dA + adVS[:, None], dA)
        GV = G @ V
        f = G @ A - lie.ad_dual_apply(V, GV) - fe
        df = G @ jnp.concatenate([dA, dV[:, n:]], 1)
        df = df - _pad_cols((_bar(GV) + lie.ad_dual_product(V, G)) @ dV, 3 * n)
        Z = jnp.concatenate([V[:, None], A[:, None], dV, dA], 1)
        return Z, jnp.concatenate([f[:, None], df], 1)

    fe = jnp.zeros((n, 6), X.dtype) if f_ext is None else f_ext
    xs = (X, adS @ X, model.screws, adS, model.inertias, fe, qd, qdd, np.arange(n))
    base = (base, jnp.zeros((6, 1 + 3 * n), X.dtype))
    Z, fdf = forward_walk(model, step, base, xs)
    dA = jnp.concatenate([Z[:, :, oA:], Z[:, :, oV + n : oA]], 2)
    return _Jet(V=Z[:, :, 0], A=Z[:, :, 1], dV=Z[:, :, oV:oA], dA=dA, f=fdf[:, :, 0],
                df=fdf[:, :, 1:])


def _backward_pass(model: Model, X: Array, adS: Array, jet: _Jet):
    """F_i = sum_c Ad*_{T_c^-1} F_c + f_i and (eqs. [55]-[56])
    F_i' = sum_c Ad*_{T_c^-1} (F_c' - ad*_{S_c} F_c q_c') + f_i'; one (6, 1 + 3n) carry per link.
    Returns F (n, 6) and F' (n, 6, 3n); tau_i' = S_i^T F_i' (eq. [56])."""
    n = model.n

    def step(acc, x):
        X_i, adS_i, f_i, df_i, i = x
        Y = acc + jnp.concatenate([f_i[:, None], df_i], 1)
        up = _add(Y, 1 + i, -adS_i.T @ Y[:, 0])  # d/dq_i Ad*_{T_i^-1} = -Ad*_{T_i^-1} ad*_{S_i}
        return Y, X_i.T @ up

    zero = jnp.zeros((6, 1 + 3 * n), X.dtype)
    xs = (X, adS, jet.f, jet.df, np.arange(n))
    Y = backward_walk(model, step, zero, xs)
    return Y[:, :, 0], Y[:, :, 1:]


def _body_jets(model: Model, q: Array, qd: Array, qdd: Array, f_ext: Array | None):
    """The body-frame first-order jets (X, ad_S, V/Vdot/f and their derivatives, F, F') that the
    second-order recursion of docs/dynamics.md §5 starts from."""
    X, adS = _kinematics(model, q)
    jet = _forward_pass(model, X, adS, qd, qdd, f_ext)
    F, dF = _backward_pass(model, X, adS, jet)
    return X, adS, jet, F, dF


class _World(NamedTuple):
    """World-frame terms of one state (docs/dynamics.md §4), leading axis n (links / joints)."""

    S: Array  # (n, 6)        joint screws S_k
    V: Array  # (n, 6)        link twists V_i
    Sdot: Array  # (n, 6)     ad_{V_p(k)} S_k
    a: Array  # (n, 6)        ad_{V_p(k)} Sdot_k - ad_{S_k} A_p(k)
    A: Array  # (n, 6)        link accelerations A_i (gravity as a base acceleration)
    G: Array  # (n, 6, 6)     link inertias G_i
    GV: Array  # (n, 6)       G_i V_i
    f: Array  # (n, 6)        link wrenches f_i
    Fs: Array  # (n, 6)       subtree sums of f (the RNEA wrenches F_j)
    Gs: Array  # (n, 6, 6)    subtree sums of G (composite inertias)
    Bs: Array  # (n, 6, 6)    subtree sums of B = G ad_V + bar(G V) + ad*_V G


def _world_terms(model: Model, q: Array, qd: Array, qdd: Array, f_ext: Array | None) -> _World:
    """The world recursions of docs/dynamics.md §4: one walk for the poses, the rest per link
    and by the ancestor mask."""
    dt = q.dtype
    T, S = space_frames(model, q)
    anc = ancestor_mask(model)  # anc[j, k]: k is j or an ancestor of j
    V = anc @ (S * qd[:, None])
    Vp = V - S * qd[:, None]
    Sdot = lie.bracket(Vp, S)  # ad_{V_p} S
    base = jnp.concatenate([jnp.zeros(3, dt), -model.gravity.astype(dt)])  # gravity as base acc.
    own = S * qdd[:, None] + Sdot * qd[:, None]  # joint i's own part of Vdot_i
    A = base + anc @ own
    G = lie.transform_inertia(T, model.inertias)
    GV = _mv(G, V)
    Y = lie.ad_dual_product(V, G)  # ad*_V G; G ad_V = Y^T (G symmetric)
    f = _mv(G, A) - lie.ad_dual_apply(V, GV)
    if f_ext is not None:
        f = f - lie.Ad_dual_inv_apply(T, f_ext)
    B = Y + jnp.swapaxes(Y, -1, -2) + _bar(GV)
    Fs, Gs, Bs = _subtree_sums(model, f, G, B)
    a = lie.bracket(Vp, Sdot) - lie.bracket(S, A - own)
    return _World(S=S, V=V, Sdot=Sdot, a=a, A=A, G=G, GV=GV, f=f, Fs=Fs, Gs=Gs, Bs=Bs)


def _columns(w: _World) -> list[tuple[Array, Array | None]]:
    """Per-joint vectors (u_k, w_k), each (n, 6), for the q, qd and qdd columns: the world form
    of d Vdot_i / dx_c is u_c + ad_{w_c} V_i for c's joint up the tree from link i, and w_c is
    that of d V_i / dx_c (docs/dynamics.md §4, §6); w is None (zero) for qdd."""
    return [(w.a, w.Sdot), (2 * w.Sdot, w.S), (w.S, None)]


def _own_blocks(w: _World, cols) -> list[Array]:
    """d_k = Gs_k u_k - Bs_k w_k for each column kind of :func:`_columns`, (n, 6) each."""
    return [_mv(w.Gs, u) - (0.0 if v is None else _mv(w.Bs, v)) for u, v in cols]


def _pair_block(model: Model, w: _World, R: Array, cols, D: list[Array]) -> Array:
    """[j, c] = R_j . (Gs_j u_c - Bs_j w_c) where c's joint k is up the tree from j (j
    included), R_j . d_c where k is a strict descendant of j, zero elsewhere: R (n, 6), cols and
    D per column kind (q, qd, qdd) -> (n, 3n) (docs/dynamics.md §4)."""
    anc = ancestor_mask(model)
    up, down = anc, anc.T - np.eye(model.n)
    PG, PB = _mv(w.Gs, R), _mv(jnp.swapaxes(w.Bs, -1, -2), R)
    return jnp.concatenate([
        up * (_outer_sum(PG, u) - (0.0 if v is None else _outer_sum(PB, v)))
        + down * _outer_sum(R, d)
        for (u, v), d in zip(cols, D)], 1)


def _first_order_terms(model: Model, w: _World, q: Array, qd: Array, qdd: Array):
    """tau (n,) and dtau/dx (n, 3n) from the world terms (docs/dynamics.md §4; the derivatives
    of eqs. [21]-[25]), joint-space terms included."""
    n, dt = model.n, q.dtype
    cols = _columns(w)
    D = _own_blocks(w, cols)
    D[0] = D[0] - lie.ad_dual_apply(w.S, w.Fs)  # q columns: -ad*_S F turns with q_k
    tau = jnp.einsum("ja,ja->j", w.S, w.Fs) + joint_space_terms(model, q, qd, qdd)
    dtau = _pair_block(model, w, w.S, cols, D)
    # Joint-space terms are diagonal in each block: stiffness (q), damping (qd), armature (qdd).
    diag = jnp.concatenate([model.stiffness, model.damping, model.armature]).astype(dt)
    return tau, dtau + jnp.tile(jnp.eye(n, dtype=dt), (1, 3)) * diag


def _first_order(model: Model, q: Array, qd: Array, qdd: Array, f_ext: Array | None):
    """tau (n,) and dtau/dx (n, 3n) in world coordinates: one walk for the poses, per-link
    6 x 6 terms, subtree sums and (n x n) contractions with the ancestor mask (docs/dynamics.md
    §4; the derivatives of eqs. [21]-[25])."""
    return _first_order_terms(model, _world_terms(model, q, qd, qdd, f_ext), q, qd, qdd)


def first_order(
    model: Model, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, f_ext: ArrayLike | None = None
) -> tuple[Array, Array]:
    """Torques and their Jacobian in one pass (the derivatives of eqs. [21]-[25] taken in world
    coordinates; see :func:`_first_order`), plus the joint-space terms (armature, damping,
    stiffness) on the diagonals. O(n^2) flops, all but one walk vectorized over links.

    Args:
      q, qd, qdd: (n,); f_ext: optional (n, 6) wrenches on each link in its own frame (constant).
    Returns:
      tau (n,) = ``inverse_dynamics(model, q, qd, qdd, f_ext)``;
      dtau_dx (n, 3n) = ``jax.jacfwd(tau)(concat(q, qd, qdd))``, columns (q, qd, qdd).
    """
    q, qd, qdd = check_state(model, q=q, qd=qd, qdd=qdd)
    return _first_order(model, q, qd, qdd, check_f_ext(model, f_ext))


def inverse_dynamics_derivatives(
    model: Model,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    f_ext: ArrayLike | None = None,
    method: str = "analytic",
) -> tuple[Array, Array, Array]:
    """(dtau_dq, dtau_dqd, dtau_dqdd), each (n, n), [i, k] = d tau_i / d (q | qd | qdd)_k
    (eqs. [47]-[56]).

    ``method="analytic"``: the recursion of :func:`first_order`; ``"autodiff"``:
    :func:`lie_opt.autodiff.inverse_dynamics_derivatives_autodiff`, i.e.
    ``jax.jacfwd(inverse_dynamics, argnums=(1, 2, 3))``, which it equals. dtau_dqdd is the mass
    matrix, armature included (:func:`lie_opt.mass_matrix`).
    """
    check_derivatives(method, "method")
    if method == "autodiff":
        return autodiff.inverse_dynamics_derivatives_autodiff(model, q, qd, qdd, f_ext)
    n = model.n
    _, J = first_order(model, q, qd, qdd, f_ext)
    return J[:, :n], J[:, n : 2 * n], J[:, 2 * n :]


# ----------------------------------------------------------------------------- second order
def _second_order(model: Model, q: Array, qd: Array, qdd: Array, f_ext: Array | None) -> Array:
    n = model.n
    X, adS, jet, F, dF = _body_jets(model, q, qd, qdd, f_ext)
    G, S = model.inertias, model.screws
    adSt = jnp.swapaxes(adS, -1, -2)
    # Joint j's local first-order inputs, all known from the first-order passes:
    # X_j V_p' and X_j Vdot_p' are V_j', Vdot_j' without joint j's own terms.
    XV = jet.V - S * qd[:, None]
    adSV = adS @ jet.dV
    XdV = jet.dV * _own_column_mask(n, 2 * n)[:, None]
    XdA = jet.dA + qd[:, None, None] * _pad_cols(adSV, 3 * n)
    XdA = XdA * _own_column_mask(n, 3 * n)[:, None]
    XA = jet.A + qd[:, None] * _mv(adS, jet.V) - S * qdd[:, None]
    loc_v = (adS @ XdV, _mv(adS, _mv(adS, XV)))
    loc_a = (adS @ XdA, _mv(adS, _mv(adS, XA)), _pad_cols(-adSV, 3 * n))  # last: ad_{V^a} S

    def fwd(p, x):
        # [57]: V^ab = X V_p^ab - ad_S(X V_p^a) q^b - ad_S(X V_p^b) q^a + ad_S ad_S(X V_p) q^a q^b
        # [58]: the same local terms for Vdot, plus ad_{V^ab} S qd + ad_{V^a} S qd^b + (a <-> b).
        X_i, adS_i, qd_i, (Yv, sv), (Ya, sa, Wa), i = x
        Vab = _local_terms(jnp.einsum("kl,lab->kab", X_i, p[0]), i, -Yv, sv)
        Aab = _local_terms(jnp.einsum("kl,lab->kab", X_i, p[1]), i, -Ya, sa)
        adS_Vab = jnp.einsum("kl,lab->kab", adS_i, Vab)
        Aab = Aab - jnp.pad(qd_i * adS_Vab, [(0, 0), (0, n), (0, n)])
        return Vab, _local_terms(Aab, n + i, Wa)

    dtype = X.dtype
    base = (jnp.zeros((6, 2 * n, 2 * n), dtype), jnp.zeros((6, 3 * n, 3 * n), dtype))
    Vab, Aab = forward_walk(model, fwd, base, (X, adS, qd, loc_v, loc_a, np.arange(n)))

    # [59]: f^ab = G Vdot^ab - ad*_{V^ab} G V - ad*_V G V^ab - ad*_{V^a} G V^b - ad*_{V^b} G V^a
    GV = _mv(G, jet.V)
    C = _bar(GV) + jnp.swapaxes(lie.ad(jet.V), -1, -2) @ G
    mixed = _ad_dual_pairs(jet.dV, G @ jet.dV)
    vab_terms = jnp.einsum("nkl,nlab->nkab", C, Vab) + mixed + jnp.swapaxes(mixed, -1, -2)
    fab = jnp.einsum("nkl,nlab->nkab", G, Aab)
    fab = fab - jnp.pad(vab_terms, [(0, 0), (0, 0), (0, n), (0, n)])
    loc_f = (adSt @ dF, _mv(adSt, _mv(adSt, F)))

    def bwd(acc, x):
        # [59]: F^ab = sum_c Ad*_{T_c^-1}(F_c^ab - ad*_S F_c^a q_c^b - ad*_S F_c^b q_c^a
        #                                  + ad*_S ad*_S F_c q_c^a q_c^b) + f^ab
        X_i, fab_i, (Yf, sf), i = x
        Fab = acc + fab_i
        return Fab, jnp.einsum("lk,lab->kab", X_i, _local_terms(Fab, i, -Yf, sf))

    zero = jnp.zeros((6, 3 * n, 3 * n), dtype)
    Fab = backward_walk(model, bwd, zero, (X, fab, loc_f, np.arange(n)))
    return jnp.einsum("nk,nkab->nab", S, Fab)  # [60]: tau_i^ab = S_i^T F_i^ab


def inverse_dynamics_second_derivatives(
    model: Model,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    f_ext: ArrayLike | None = None,
    method: str = "analytic",
) -> Array:
    """The full second-derivative tensor d2tau_dx2 (n, 3n, 3n), [i, a, b] =
    d^2 tau_i / dx_a dx_b with x = concat(q, qd, qdd) (eqs. [57]-[60], docs/dynamics.md §5).

    ``method="analytic"``: the first-order passes, then the recursion of docs/dynamics.md §5 with
    6 x 2n x 2n (twist) and 6 x 3n x 3n (acceleration, wrench) carries per link, O(n^3) flops and
    memory; ``"autodiff"``: :func:`lie_opt.autodiff.inverse_dynamics_second_derivatives_autodiff`,
    i.e. ``jax.jacfwd(jax.jacfwd(tau))(x)``, which it equals. The joint-space terms are linear
    and contribute nothing. Symmetric in (a, b); the (qdd, qdd) and (qd, qdd) blocks are zero.
    For lam^T d2tau use :func:`inverse_dynamics_contracted_hessian`, which is much cheaper.
    """
    check_derivatives(method, "method")
    if method == "autodiff":
        return autodiff.inverse_dynamics_second_derivatives_autodiff(model, q, qd, qdd, f_ext)
    q, qd, qdd = check_state(model, q=q, qd=qd, qdd=qdd)
    return _second_order(model, q, qd, qdd, check_f_ext(model, f_ext))


# ----------------------------------------------------------------------------- contracted
def _contracted_terms(model: Model, w: _World, qd: Array, qdd: Array, lam: Array) -> Array:
    """lam . d2tau/dx2 (3n, 3n) from the world terms: the body-frame contraction of
    docs/dynamics.md §6 with every jet in its world form, so that each is a per-column vector
    masked by the ancestor relation and every sum over links a subtree sum or an outer product
    (docs/dynamics.md §6)."""
    n = model.n
    anc = ancestor_mask(model)
    S, V, G = w.S, w.V, w.G
    cols = _columns(w)  # d Vdot_i/dx_c = u_c + ad_{w_c} V_i, d V_i/dx_c = w_c (c's joint <= i)
    zero = jnp.zeros_like(S)
    U = jnp.concatenate([u for u, _ in cols])
    W = jnp.concatenate([zero if v is None else v for _, v in cols])
    Lam = anc @ (S * lam[:, None])  # Lam_i = sum_{j <= i} lam_j S_j, the multipliers' twist
    L = lie.bracket(Lam - S * lam[:, None], S)  # d Lam_i/dq_k = ad_{Lam_p(k)} S_k (k <= i)

    # Bilinear part P = sum_j Lam_j'^T f_j' (q rows): f_j' = G_j u_c - B_j w_c summed over the
    # links below both j's and c's joints.
    P = _pair_block(model, w, L, cols, _own_blocks(w, cols))
    # V'^T K V' with K = ad*_Lam G + G ad_Lam (symmetric): v_a . Ks_l v_b, l the deeper joint.
    K = lie.ad_dual_product(Lam, G)
    alpha = _mv(G, Lam)
    Ks, abar = _subtree_sums(model, K + jnp.swapaxes(K, -1, -2), alpha)
    W2 = W[: 2 * n]  # the q and qd columns
    KW = jnp.concatenate([_mv(Ks, w.Sdot), _mv(Ks, S)])
    VKV = (np.tile(anc, (2, 2)) * _outer_sum(KW, W2)
           + np.tile(anc.T - np.eye(n), (2, 2)) * _outer_sum(W2, KW))

    # Linear part: weights alpha . Vdot^ab + beta . V^ab + gamma . Lam^ab, swept to the root as
    # subtree sums (the world form of the adjoint sweep); the ad_{V^ab} S qd term of Vdot^ab
    # moves -qd ad*_S alphabar onto V^ab's weight; gammabar = F.
    beta = _mv(_bar(w.GV), Lam) + _mv(G, lie.bracket(Lam, V))
    ua = lie.ad_dual_apply(S, abar)
    ub = lie.ad_dual_apply(S, _subtree_sums(model, beta - qd[:, None] * ua))
    ug = lie.ad_dual_apply(S, w.Fs)

    # Local terms of joint j: a row in q_j over the columns of strict ancestors (ua . (u_c +
    # ad_{w_c} V_j) + (ub + qd ad*_S ua) . w_c + ug . l_c), a row in qd_j over the q and qd
    # columns of j and its ancestors (ua . w_c), and the (q_j, q_j) entries s_j.
    strict = np.tile(anc - np.eye(n), (1, 3))
    Rw = ub + qd[:, None] * lie.ad_dual_apply(S, ua) - lie.ad_dual_apply(V, ua)
    Rq = -strict * (_outer_sum(ua, U) + _outer_sum(Rw, W) + _pad_cols(_outer_sum(ug, L), 3 * n))
    Rqd = -_pad_cols(np.tile(anc, (1, 2)) * _outer_sum(ua, W2), 3 * n)
    XA = w.A + qd[:, None] * lie.bracket(S, V) - S * qdd[:, None]
    s = (
        jnp.einsum("jk,jk->j", ua, lie.bracket(S, XA))
        + jnp.einsum("jk,jk->j", ub, lie.bracket(S, V))
        + jnp.einsum("jk,jk->j", ug, lie.bracket(S, Lam))
    )

    # H = M + M^T with M = P + R + VKV / 2 + diag(s) / 2.
    top = P + Rq + jnp.pad(jnp.diag(0.5 * s), [(0, 0), (0, 2 * n)])
    M = jnp.concatenate([top, Rqd, jnp.zeros((n, 3 * n), top.dtype)])
    M = M + jnp.pad(0.5 * VKV, [(0, n), (0, n)])
    return M + M.T


def _contracted(
    model: Model, q: Array, qd: Array, qdd: Array, lam: Array, f_ext: Array | None
) -> Array:
    return _contracted_terms(model, _world_terms(model, q, qd, qdd, f_ext), qd, qdd, lam)


def _torques_jacobian_contracted(model: Model, q: Array, qd: Array, qdd: Array, weights,
                                 f_ext: Array | None) -> tuple[Array, Array, Array]:
    """tau (n,), dtau/dx (n, 3n) and lam . d2tau/dx2 (3n, 3n) with lam = weights(tau, dtau/dx),
    from one set of world terms (docs/dynamics.md §4, §6)."""
    w = _world_terms(model, q, qd, qdd, f_ext)
    tau, D = _first_order_terms(model, w, q, qd, qdd)
    lam = weights(tau, D)
    return tau, D, _contracted_terms(model, w, qd, qdd, lam)


def inverse_dynamics_contracted_hessian(
    model: Model,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    lam: ArrayLike,
    f_ext: ArrayLike | None = None,
    method: str = "analytic",
) -> Array:
    """H = sum_i lam_i d^2 tau_i / dx^2, (3n, 3n), without forming the (n, 3n, 3n) tensor
    (docs/dynamics.md §6; the contraction of eqs. [57]-[60] that the cost Hessian needs).

    ``method="autodiff"``: :func:`lie_opt.autodiff.inverse_dynamics_contracted_hessian_autodiff`,
    i.e. ``jax.jacfwd(jax.grad(lambda x: lam @ tau(x)))(x)``, which the analytic pass equals.

    The analytic pass differentiates phi = lam . tau = sum_j Lam_j . f_j twice, every jet in
    world coordinates: the world terms of :func:`first_order`, subtree sums and outer products,
    O(n^2) flops and memory (docs/dynamics.md §6).

    Args:
      q, qd, qdd, lam: (n,); f_ext: optional (n, 6) link wrenches.
    Returns:
      H (3n, 3n), symmetric, axes (q, qd, qdd) x (q, qd, qdd).
    """
    check_derivatives(method, "method")
    if method == "autodiff":
        return autodiff.inverse_dynamics_contracted_hessian_autodiff(model, q, qd, qdd, lam, f_ext)
    q, qd, qdd, lam = check_state(model, q=q, qd=qd, qdd=qdd, lam=lam)
    return _contracted(model, q, qd, qdd, lam, check_f_ext(model, f_ext))
