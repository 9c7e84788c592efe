"""Exact recursive first and second derivatives of the joint torques (docs/dynamics.md §4-§7;
paper eqs. [47]-[60]).

Every function is written for one state and is pure, jittable and vmappable; batch with
``jax.vmap``. The parameters are x = concat(q, qd, qdd), 3n of them, in that order:
column (or axis) k < n is q_k, n <= k < 2n is qd_{k-n}, 2n <= k is qdd_{k-2n}.

Shapes and axis order:
  * first derivatives: ``dtau_dx[i, a] = d tau_i / d x_a``, (n, 3n);
  * second derivatives: ``d2tau_dx2[i, a, b] = d^2 tau_i / d x_a d x_b``, (n, 3n, 3n);
  * contracted Hessian: ``H[a, b] = sum_i lam_i d^2 tau_i / d x_a d x_b``, (3n, 3n).

All passes work in world coordinates, where every quantity of joint k's subtree moves rigidly
with q_k: one walk for the link poses, per-link 6 x 6 terms, subtree sums and (n x 3n) outer
products masked by the ancestor relation, no per-link carries of derivative columns
(docs/dynamics.md §4-§6). The second derivatives are those of the paper's body-frame recursion
[57]-[60], each body-frame jet replaced by its world form; the full tensor is the contracted
Hessian of every unit weight vector, their jets in closed form, all n at once. Every pass has
an autodiff twin in :mod:`lie_opt.autodiff`; the tests compare the two.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from . import autodiff, lie
from .checks import check_f_ext, check_state
from .dynamics import ancestor_mask, joint_space_terms, space_frames
from .interface import check_derivatives
from .model import Model
from .platforms import default_platform
from .tree import link_segments

__all__ = [
    "first_order",
    "inverse_dynamics_derivatives",
    "inverse_dynamics_second_derivatives",
    "inverse_dynamics_contracted_hessian",
]

# ----------------------------------------------------------------------------- small helpers
def _bar(w: Array) -> Array:
    """bar(w) = [[hat(m), hat(f)], [hat(f), 0]] for a wrench w = (m, f), (..., 6) -> (..., 6, 6),
    so that ad*_x w = bar(w) x for every twist x (and bar(w)^T = -bar(w))."""
    m, f = lie.hat(w[..., :3]), lie.hat(w[..., 3:])
    return jnp.concatenate(
        [jnp.concatenate([m, f], -1), jnp.concatenate([f, jnp.zeros_like(f)], -1)], -2
    )


def _mv(M: Array, v: Array) -> Array:
    """Per-link matrix-vector products: (n, 6, 6) x (n, 6) -> (n, 6)."""
    return jnp.einsum("nij,nj->ni", M, v)


def _dots(a: Array, b: Array) -> Array:
    """Dot products along the last axis, broadcasting: (..., 6) x (..., 6) -> (...)."""
    return jnp.sum(a * b, -1)


# Up to this many links the subtree sums are additions from the leaves up (at n = 7 on a CPU
# they halve the first derivatives' time once the other products are elementwise); beyond, from
# 9 links, XLA's CPU backend splits the additions' stack into a loop per link.
SUBTREE_ADDITIONS_MAX_LINKS = 8
# Beyond SUBTREE_ADDITIONS_MAX_LINKS, on these platforms (that of JAX's default device at trace
# time), a tree of at most SUBTREE_SEGMENT_SUMS_MAX segments (runs of links, each the child of the
# one before: one for a serial chain) sums each segment as a reverse cumulative sum along its
# links, the totals of the segments hanging from a link added to that link first: no links-major
# copies of the per-link terms, which the product with the ancestor mask needs. On a CPU the
# first derivatives ran 1.27-1.28x faster at n = 14, 1.08-1.10x on the Panda, 1.05-1.08x at
# n = 28, the contracted Hessian 1.11-1.19x at n = 14, the rest within 0.98-1.13x
# (benchmarks/results/subtree_sums_cpu/); on an H100, in two runs, the contracted Hessian
# 1.01-1.12x from the Panda to n = 64, the first derivatives 1.11-1.12x at n = 14 and 0.95-1.09x
# elsewhere, the full tensor 1.02x (benchmarks/results/gpu_packed_sums/, sums_head*.txt).
# Other trees and platforms take the product.
SEGMENT_SUMS_PLATFORMS = ("cpu", "gpu")
SUBTREE_SEGMENT_SUMS_MAX = 8


def _subtree_sums(model: Model, x: Array) -> Array:
    """sum of x over each link's subtree (the link and its descendants), (n, ...) -> (n, ...):
    ``einsum("ij,i...->j...", ancestor_mask(model), x)``, up to SUBTREE_ADDITIONS_MAX_LINKS links
    as n - 1 additions from the leaves up (links are in topological order), beyond as cumulative
    sums per segment (:func:`_segment_sums`) for trees of at most SUBTREE_SEGMENT_SUMS_MAX
    segments on SEGMENT_SUMS_PLATFORMS."""
    if model.n > SUBTREE_ADDITIONS_MAX_LINKS:
        segments = link_segments(model.parents)
        if len(segments) <= SUBTREE_SEGMENT_SUMS_MAX and default_platform() in SEGMENT_SUMS_PLATFORMS:
            return _segment_sums(model, segments, x)
        return jnp.einsum("ij,i...->j...", ancestor_mask(model), x)
    acc = [x[i] for i in range(model.n)]
    for i in reversed(range(1, model.n)):
        p = model.parents[i]
        if p >= 0:
            acc[p] = acc[p] + acc[i]
    return jnp.stack(acc)


def _segment_sums(model: Model, segments: list[tuple[int, int]], x: Array) -> Array:
    """Subtree sums of x (n, ...) over the links [s, e) of each segment: the segments from the
    last up, each a reverse cumulative sum of its rows, its first row (its whole subtree's sum)
    added to the row of its first link's parent before that link's segment is summed."""
    segment_of = {i: k for k, (s, e) in enumerate(segments) for i in range(s, e)}
    hanging: dict[int, list[tuple[int, Array]]] = {}  # segment -> (its link, a child segment's sum)
    sums: list[Array] = [None] * len(segments)
    for k in reversed(range(len(segments))):
        s, e = segments[k]
        rows = x[s:e]
        for i, total in hanging.pop(k, []):  # slices, not a scatter (fused_vmap has no scatter)
            r = i - s
            rows = jnp.concatenate([rows[:r], rows[r:r + 1] + total[None], rows[r + 1:]])
        sums[k] = jax.lax.cumsum(rows, axis=0, reverse=True)
        p = model.parents[s]
        if p >= 0:
            hanging.setdefault(segment_of[p], []).append((p, sums[k][0]))
    return jnp.concatenate(sums)


# ------------------------------------------------------------------ world terms, first order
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
    SF: Array  # (n, 6)       ad*_{S_j} F_j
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
    Fs, Gs, Bs = (_subtree_sums(model, x) for x in (f, G, B))
    a = lie.bracket(Vp, Sdot) - lie.bracket(S, A - own)
    return _World(S=S, V=V, Sdot=Sdot, a=a, A=A, G=G, GV=GV, f=f, Fs=Fs,
                  SF=lie.ad_dual_apply(S, Fs), Gs=Gs, Bs=Bs)


def _columns(w: _World) -> list[tuple[Array, Array | None]]:
    """Per-joint vectors (u_k, w_k), each (n, 6), for the q, qd and qdd columns: the world form
    of d Vdot_i / dx_c is u_c + ad_{w_c} V_i for c's joint up the tree from link i, and w_c is
    that of d V_i / dx_c (docs/dynamics.md §4, §6); w is None (zero) for qdd."""
    return [(w.a, w.Sdot), (2 * w.Sdot, w.S), (w.S, None)]


def _own_blocks(w: _World, cols: list[tuple[Array, Array | None]]) -> list[Array]:
    """d_k = Gs_k u_k - Bs_k w_k for each column kind of :func:`_columns`, (n, 6) each."""
    return [_mv(w.Gs, u) - (0.0 if v is None else _mv(w.Bs, v)) for u, v in cols]


# From this many links the products X_j . Y_c over all pairs of joints are dots, which XLA's CPU
# backend runs as a batched matrix product; below, k broadcast products, one fused elementwise
# loop over the batch. On a CPU the dots cost 1.4x for the first derivatives and the contracted
# Hessian at n = 2 and 1.05-1.15x for the first derivatives at n = 7 to 14 (the second-order
# passes within 10%); from 28 links the two forms trade places between runs
# (benchmarks/results/hessian_blocks_cpu/).
DENSE_PRODUCTS_MIN_LINKS = 32


def _pairs(X: Array, Y: Array) -> Array:
    """[..., j, c] = X_j . Y_c: X (..., n, k) rows per link, Y (..., c, k) -> (..., n, c),
    leading axes broadcast."""
    if X.shape[-2] < DENSE_PRODUCTS_MIN_LINKS:
        return lie.small_matmul(X, jnp.swapaxes(Y, -1, -2))
    return jnp.einsum("...jk,...ck->...jc", X, Y)


def _column_vectors(cols: list[tuple[Array, Array | None]]) -> Array:
    """[u_c, w_c] of every column c of :func:`_columns`, (3n, 12) (w_c zero for qdd)."""
    return jnp.concatenate([jnp.concatenate([u, jnp.zeros_like(u) if v is None else v], -1)
                            for u, v in cols])


def _tree_products(model: Model, X: Array, U: Array, R: Array, D: Array) -> Array:
    """[..., j, c] = X_j . U_c where c's joint is up the tree from j's (j included), R_j . D_c
    where it is a strict descendant, zero elsewhere: X (..., n, k), U (3n, k), R (..., n, 6),
    D (3n, 6) -> (..., n, 3n). Two products over all 3n columns (:func:`_pairs`), then the masks
    (docs/dynamics.md §4, §6)."""
    anc = ancestor_mask(model)
    return np.tile(anc, 3) * _pairs(X, U) + np.tile(anc.T - np.eye(model.n), 3) * _pairs(R, D)


def _first_order_terms(
    model: Model, w: _World, q: Array, qd: Array, qdd: Array
) -> tuple[Array, Array]:
    """tau (n,) and dtau/dx (n, 3n) from the world terms (docs/dynamics.md §4; the derivatives
    of eqs. [21]-[25]), joint-space terms included."""
    n, dt = model.n, q.dtype
    cols = _columns(w)
    D = _own_blocks(w, cols)
    D[0] = D[0] - w.SF  # q columns: -ad*_S F turns with q_k
    tau = _dots(w.S, w.Fs) + joint_space_terms(model, q, qd, qdd)
    # [j, c] = S_j . (Gs_j u_c - Bs_j w_c) where c's joint is up the tree from j, S_j . d_c
    # where it is a strict descendant (docs/dynamics.md §4).
    PG, PB = _mv(w.Gs, w.S), _mv(jnp.swapaxes(w.Bs, -1, -2), w.S)
    dtau = _tree_products(model, jnp.concatenate([PG, -PB], -1), _column_vectors(cols), w.S,
                          jnp.concatenate(D))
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


# ----------------------------------------------------------------------------- contracted
def _contracted_terms(model: Model, w: _World, qd: Array, qdd: Array, lam: Array) -> Array:
    """lam . d2tau/dx2 (3n, 3n) from the world terms: the body-frame contraction of
    docs/dynamics.md §6 with every jet in its world form, so that each is a per-column vector
    masked by the ancestor relation and every sum over links a subtree sum or an outer product.
    lam (n,); returns (3n, 3n)."""
    anc = ancestor_mask(model)
    S, V, G, Sdot = w.S, w.V, w.G, w.Sdot
    Lam = anc @ (S * lam[:, None])  # (n, 6) Lam_i = sum_{j <= i} lam_j S_j, the multipliers' twist
    # (n, 6) world form of d Lam_i/dq_k (its derivative less the frame's turn ad_{S_k} Lam_i):
    # ad_{Lam_p(k)} S_k for k <= i
    L = lie.bracket(Lam - S * lam[:, None], S)

    # V'^T K V' with K = ad*_Lam G + G ad_Lam (symmetric): w_a . Ks_m w_b, m the deeper joint;
    # M takes its entries whose column joint is up the tree from the row's, halved where the two
    # are the same joint. KSd, KS (n, 6): Ks_k w_k for joint k's q (Sdot_k) and qd (S_k) rows.
    K = lie.ad_dual_product(Lam, G)
    alpha = _mv(G, Lam)
    Ks = _subtree_sums(model, K + jnp.swapaxes(K, -1, -2))
    abar = _subtree_sums(model, alpha)
    KSd, KS = _mv(Ks, Sdot), _mv(Ks, S)

    # Linear part: weights alpha . Vdot^ab + beta . V^ab + gamma . Lam^ab, swept to the root as
    # subtree sums (the world form of the adjoint sweep); the ad_{V^ab} S qd term of Vdot^ab
    # moves -qd ad*_S alphabar onto V^ab's weight; gammabar = F.
    beta = _mv(_bar(w.GV), Lam) + _mv(G, lie.bracket(Lam, V))
    ua = lie.ad_dual_apply(S, abar)
    ub = lie.ad_dual_apply(S, _subtree_sums(model, beta - qd[:, None] * ua))
    Rw = ub + qd[:, None] * lie.ad_dual_apply(S, ua) - lie.ad_dual_apply(V, ua)  # (n, 6) on w_c
    SXA, SV = _local_brackets(w, qd, qdd)
    s = _dots(ua, SXA) + _dots(ub, SV) + _dots(w.SF, lie.bracket(S, Lam))  # ug = ad*_S F = SF

    PG, PB = jnp.einsum("mab,mb->ma", w.Gs, L), jnp.einsum("mba,mb->ma", w.Bs, L)
    return _hessian_blocks(model, w, _Jets(L=L, ua=ua, Rw=Rw, KSd=KSd, KS=KS, s=s, PG=PG, PB=PB))


def _local_brackets(w: _World, qd: Array, qdd: Array) -> tuple[Array, Array]:
    """ad_{S_j} (X Vdot_p)_j and ad_{S_j} V_j (n, 6), with (X Vdot_p)_j = A_j + qd_j ad_{S_j} V_j
    - S_j qdd_j: the arms of the diagonal's local term s (docs/dynamics.md §6)."""
    XA = w.A + qd[:, None] * lie.bracket(w.S, w.V) - w.S * qdd[:, None]
    return lie.bracket(w.S, XA), lie.bracket(w.S, w.V)


class _Jets(NamedTuple):
    """The weight-dependent terms of contracted Hessians (docs/dynamics.md §6): for one weight
    vector each (n, 6) but s (n,), the leading axis over links / joints; for several, leading
    axes (..., n)."""

    L: Array  # world form of d Lam_j / dq_j
    ua: Array  # ad*_S abar, abar the subtree sums of G Lam
    Rw: Array  # the local weight on w_c
    KSd: Array  # Ks_j Sdot_j
    KS: Array  # Ks_j S_j
    s: Array  # the diagonal's local second-order term
    PG: Array  # Gs_j L_j
    PB: Array  # Bs_j^T L_j


def _hessian_blocks(model: Model, w: _World, jets: _Jets) -> Array:
    """H = M + M^T (..., 3n, 3n) from the jets of one weight vector, or of several along the
    jets' leading axes (docs/dynamics.md §6).

    M's q rows: the bilinear part sum_j Lam_j'^T f_j' (f_j' = G_j u_c - B_j w_c summed over the
    links below both j's and c's joints: Gs L . u_c - Bs^T L . w_c up the tree, L_j . d_c down
    it), joint j's local terms over its strict ancestors' columns (-ua . u_c - Rw . w_c, and
    -ug . L_c on q columns, ug = ad*_S F) and KSd . w_c up the tree (j included): the row
    vectors [Aq, Bq] (..., n, 12) against [u_c, w_c] and L against d_c, one product over all 3n
    columns each, then the masks. On the diagonal (c = j) the local terms are removed, KSd . w
    halved and s / 2 added. M's qd rows: Aqd . w_c up the tree, KS . w halved on the diagonal.
    M's qdd rows are zero."""
    anc, eye = ancestor_mask(model), np.eye(model.n)
    S, Sdot, ug = w.S, w.Sdot, w.SF
    L, ua, Rw, KSd, KS, s, PG, PB = jets
    cols = _columns(w)  # d Vdot_i/dx_c = u_c + ad_{w_c} V_i, d V_i/dx_c = w_c (c's joint <= i)
    (a, _), (u_qd, _), _ = cols
    Aq, Bq, Aqd = PG - ua, KSd - PB - Rw, KS - ua
    M_q = _tree_products(model, jnp.concatenate([Aq, Bq], -1), _column_vectors(cols), L,
                         jnp.concatenate(_own_blocks(w, cols)))
    ugL = _pairs(ug, L)
    zero = jnp.zeros_like(ugL)
    M_q = M_q - jnp.concatenate([anc * ugL, zero, zero], -1)
    d_q = jnp.concatenate([
        _dots(ua, a) + _dots(Rw - 0.5 * KSd, Sdot) + _dots(ug, L) + 0.5 * s,
        _dots(ua, u_qd) + _dots(Rw - 0.5 * KSd, S), _dots(ua, S)], -1)  # (..., 3n)
    d_qd = jnp.concatenate([_dots(KS, Sdot), _dots(KS, S)], -1)  # (..., 2n)
    M_qd = (np.tile(anc, 2) * _pairs(Aqd, jnp.concatenate([Sdot, S]))
            - 0.5 * np.tile(eye, 2) * d_qd[..., None, :])
    M = jnp.concatenate([M_q + np.tile(eye, 3) * d_q[..., None, :],
                         jnp.concatenate([M_qd, zero], -1), jnp.concatenate([zero] * 3, -1)], -2)
    return M + jnp.swapaxes(M, -1, -2)


def _contracted(
    model: Model, q: Array, qd: Array, qdd: Array, lam: Array, f_ext: Array | None
) -> Array:
    """lam . d2tau/dx2 (3n, 3n) of one state (docs/dynamics.md §6)."""
    return _contracted_terms(model, _world_terms(model, q, qd, qdd, f_ext), qd, qdd, lam)


def _torques_jacobian_contracted(
    model: Model, q: Array, qd: Array, qdd: Array,
    weights: Callable[[Array, Array], Array], f_ext: Array | None,
) -> tuple[Array, Array, Array]:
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


# ----------------------------------------------------------------------------- second order
# On these platforms (that of JAX's default device at trace time, :func:`default_platform`: a CPU
# chosen with jax.default_device on a GPU host counts as a CPU) the unit jets' per-pair products
# are taken on the related pairs only, gathered and spread back with zeros: on a CPU the full
# tensor runs 1.04-1.18x faster up to 14 links. Elsewhere they are taken over all n^2 pairs and
# masked: on an H100 the gathered form runs at 0.73-0.90x its speed
# (benchmarks/results/unit_jets_cpu/).
GATHERED_PAIRS_BACKENDS = ("cpu",)


def _unit_jets(model: Model, w: _World, qd: Array, qdd: Array) -> _Jets:
    """The jets of :func:`_contracted_terms` for every unit weight vector lam = e_i at once,
    leading axes (i, link). With lam = e_i the multipliers' twist is S_i on
    i's subtree and zero elsewhere, so every subtree sum of a weighted term is the subtree sum
    of its unweighted factor at the deeper of i and the link, applied to S_i (docs/dynamics.md
    §5). Each such product is a per-link 6 x 6 matrix times a per-link vector, the matrix at m
    (m in i's subtree) or at i (m a strict ancestor of i), on a CPU taken on those pairs only
    (GATHERED_PAIRS_BACKENDS); a pair's bracket ad_{S_i} x_m moves onto the matrix,
    A ad_{S_i} x_m = -(A ad_{x_m}) S_i: no per-pair 6 x 6 matrices."""
    anc, n = ancestor_mask(model), model.n
    sub = anc.T[..., None]  # [i, m]: m in i's subtree
    up = (anc - np.eye(n))[..., None]  # [i, m]: m a strict ancestor of i
    in_subtree, above = np.nonzero(anc.T), np.nonzero(anc - np.eye(n))  # those pairs (i, m)
    gathered = default_platform() in GATHERED_PAIRS_BACKENDS  # else all pairs, masked
    S, V, Sdot, Gs = w.S, w.V, w.Sdot, w.Gs
    Si, Sm, Vm = S[:, None], S[None], V[None]
    Vp = V - S * qd[:, None]

    def on_pairs(vals: Array, pairs: tuple) -> Array:  # (P, 6) on pairs -> (n, n, 6), 0 elsewhere
        slot = np.full((n, n), len(pairs[0]))
        slot[pairs] = np.arange(len(pairs[0]))
        return jnp.concatenate([vals, jnp.zeros((1,) + vals.shape[1:], vals.dtype)])[slot]

    def at_m(A: Array, v: Array) -> Array:  # [i, m] = A_m v_i for m in i's subtree, else 0
        if not gathered:
            return sub * lie.small_matmul(A[None], v[:, None, :, None])[..., 0]
        i, m = in_subtree
        return on_pairs(lie.small_matmul(A[m], v[i][..., None])[..., 0], in_subtree)

    def at_i(A: Array, v: Array) -> Array:  # [i, m] = A_i v_m for m above i, else 0
        if not gathered:
            return up * lie.small_matmul(A[:, None], v[None, :, :, None])[..., 0]
        i, m = above
        return on_pairs(lie.small_matmul(A[i], v[m][..., None])[..., 0], above)

    def deeper(A: Array, v: Array, of: str) -> Array:  # A at the deeper link times v_i or v_m
        own = _mv(A, v)
        if of == "i":
            return at_m(A, v) + up * own[:, None]
        return sub * own[None] + at_i(A, v)

    def times_ad(A: Array, x: Array) -> Array:  # (n, 6, 6) A_k ad_{x_k}
        return lie.small_matmul(A, lie.ad(x))

    # Ks_im = ad*_{S_i} Gs_d + Gs_d ad_{S_i}, Gs_d the composite inertia at the deeper of i, m.
    GadS = times_ad(Gs, S)
    PG = -at_m(GadS, S)  # Gs_m L_im, L_im = ad_{S_i} S_m on i's subtree
    Sis = lie.bracket(Si, Sm)  # ad_{S_i} S_m
    KSd = (lie.ad_dual_apply(Si, deeper(Gs, Sdot, "m"))
           - at_m(times_ad(Gs, Sdot), S) + at_i(GadS, Sdot))
    KS = lie.ad_dual_apply(Si, deeper(Gs, S, "m")) + PG + at_i(GadS, S)
    ua = lie.ad_dual_apply(Sm, deeper(Gs, S, "i"))
    # Subtree sums of beta - qd ua: E = bar(G V) - G ad_V - qd ad*_S Gs summed below the deeper
    # link, applied to S_i, and for m above i the path from m to i's parent: ad*_{Vp_i - Vp_m}.
    Y = lie.ad_dual_product(V, w.G)
    E = _subtree_sums(model, _bar(w.GV) - jnp.swapaxes(Y, -1, -2)
                      - qd[:, None, None] * lie.ad_dual_product(S, Gs))
    GS = _mv(Gs, S)
    ub = lie.ad_dual_apply(Sm, deeper(E, S, "i")
                           - up * lie.ad_dual_apply(Vp[:, None] - Vp[None], GS[:, None]))
    Rw = ub + qd[None, :, None] * lie.ad_dual_apply(Sm, ua) - lie.ad_dual_apply(Vm, ua)
    SXA, SV = _local_brackets(w, qd, qdd)
    s = _dots(ua, SXA) + _dots(ub, SV) - sub[..., 0] * _dots(w.SF, Sis)  # SF . ad_{S_m} Lam_m
    PB = -at_m(times_ad(jnp.swapaxes(w.Bs, -1, -2), S), S)  # Bs_m^T L_im
    return _Jets(L=sub * Sis, ua=ua, Rw=Rw, KSd=KSd, KS=KS, s=s, PG=PG, PB=PB)


def _second_order(model: Model, q: Array, qd: Array, qdd: Array, f_ext: Array | None) -> Array:
    """d2tau/dx2 (n, 3n, 3n): tau_i's Hessian is the contracted Hessian of the unit weight
    vector e_i (it is linear in lam); the jets of all n at once (:func:`_unit_jets`), then the
    blocks of each (docs/dynamics.md §5)."""
    w = _world_terms(model, q, qd, qdd, f_ext)
    return _hessian_blocks(model, w, _unit_jets(model, w, qd, qdd))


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

    ``method="analytic"``: the contracted Hessian's blocks (docs/dynamics.md §6) of every unit
    weight vector, their jets in closed form (§5), O(n^3) flops and memory; ``"autodiff"``:
    :func:`lie_opt.autodiff.inverse_dynamics_second_derivatives_autodiff`, i.e.
    ``jax.jacfwd(jax.jacfwd(tau))(x)``, which it equals. The joint-space terms are linear
    and contribute nothing. Symmetric in (a, b); the (qdd, qdd) and (qd, qdd) blocks are zero.
    For lam^T d2tau use :func:`inverse_dynamics_contracted_hessian`, which is much cheaper.
    """
    check_derivatives(method, "method")
    if method == "autodiff":
        return autodiff.inverse_dynamics_second_derivatives_autodiff(model, q, qd, qdd, f_ext)
    q, qd, qdd = check_state(model, q=q, qd=qd, qdd=qdd)
    return _second_order(model, q, qd, qdd, check_f_ext(model, f_ext))
