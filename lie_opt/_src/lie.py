"""SE(3) and its Lie algebra (docs/spatial_algebra.md; paper eqs. [10]-[20]).

Conventions (the paper's and Modern Robotics'): a twist is V = (w, v), angular part first; a
wrench is F = (m, f), moment first; frames compose left to right, T_a_c = T_a_b @ T_b_c.
The small primitives broadcast over leading axes; everything else in lie_opt is written for one
instance and batched with ``jax.vmap``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax
from jax import Array
from jax.typing import ArrayLike

__all__ = [
    "cross",
    "hat",
    "vee",
    "twist_hat",
    "twist_vee",
    "exp_so3",
    "log_so3",
    "exp",
    "log",
    "inverse",
    "Ad",
    "Ad_inv",
    "Ad_dual",
    "Ad_apply",
    "Ad_dual_inv_apply",
    "transform_inertia",
    "ad",
    "ad_dual",
    "bracket",
    "ad_dual_product",
    "ad_dual_apply",
    "spatial_inertia",
    "compose",
    "small_matmul",
]

# Below this angle the closed forms lose digits; Taylor series take over (docs/spatial_algebra.md §2).
_SMALL = 1e-3


def _component(x: Array, i: int, axis: int) -> Array:
    """x[..., i, ...] along ``axis`` (that axis dropped)."""
    return lax.index_in_dim(x, i, axis % x.ndim, keepdims=False)


@functools.partial(jax.jit, static_argnames="axis")
def cross(a: ArrayLike, b: ArrayLike, axis: int = -1) -> Array:
    """a x b along ``axis`` (length 3) of arrays of one rank that broadcast, from the scalar
    components taken along ``axis`` (``jnp.cross`` moves the axis last and back)."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    if a.ndim != b.ndim or a.shape[axis] != 3 or b.shape[axis] != 3:
        raise ValueError(f"a, b: expected arrays of one rank with length 3 along axis {axis}, "
                         f"got shapes {a.shape} and {b.shape}")
    a0, a1, a2 = (_component(a, i, axis) for i in range(3))
    b0, b1, b2 = (_component(b, i, axis) for i in range(3))
    return jnp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis)


def hat(w: ArrayLike) -> Array:
    """[w]: (..., 3) -> (..., 3, 3) skew-symmetric matrix, [w] x = w x x."""
    w = jnp.asarray(w)
    z = jnp.zeros_like(w[..., 0])
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    return jnp.stack(
        [
            jnp.stack([z, -wz, wy], -1),
            jnp.stack([wz, z, -wx], -1),
            jnp.stack([-wy, wx, z], -1),
        ],
        -2,
    )


def vee(W: ArrayLike) -> Array:
    """Inverse of :func:`hat`: (..., 3, 3) -> (..., 3), from the skew part of W."""
    W = jnp.asarray(W)
    return 0.5 * jnp.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1
    )


def twist_hat(V: ArrayLike) -> Array:
    """[V]: (..., 6) twist (w, v) -> (..., 4, 4) element of se(3)."""
    V = jnp.asarray(V)
    top = jnp.concatenate([hat(V[..., :3]), V[..., 3:, None]], -1)
    bottom = jnp.zeros(V.shape[:-1] + (1, 4), V.dtype)
    return jnp.concatenate([top, bottom], -2)


def twist_vee(X: ArrayLike) -> Array:
    """Inverse of :func:`twist_hat`: (..., 4, 4) -> (..., 6)."""
    X = jnp.asarray(X)
    return jnp.concatenate([vee(X[..., :3, :3]), X[..., :3, 3]], -1)


def _safe_norm(w: Array) -> tuple[Array, Array, Array]:
    """(small, |w|^2, t): the mask |w| < _SMALL, |w|^2, and |w| safe to divide by (the "double
    where": the closed forms see a dummy t = 1 near zero, so neither they nor their gradients
    produce NaN)."""
    t2 = jnp.sum(w * w, -1)
    small = t2 < _SMALL**2
    t2_safe = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2_safe)
    return small, t2, t


def _exp_coefficients(w: Array) -> tuple[Array, Array, Array]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3 with t = |w|, finite and
    smooth at t = 0 (Taylor series there)."""
    small, t2, t = _safe_norm(w)
    s, c = jnp.sin(t), jnp.cos(t)
    A = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, s / t)
    B = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - c) / (t * t))
    C = jnp.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - s) / (t * t * t))
    return A, B, C


def exp_so3(w: ArrayLike) -> Array:
    """Rodrigues' formula: (..., 3) -> (..., 3, 3) rotation exp([w])."""
    w = jnp.asarray(w)
    A, B, _ = _exp_coefficients(w)
    return jnp.eye(3, dtype=w.dtype) + A[..., None, None] * hat(w) + B[..., None, None] * _hat2(w)


def exp(V: ArrayLike) -> Array:
    """exp([V]) for a twist V = (w, v): (..., 6) -> (..., 4, 4) (docs/spatial_algebra.md §2)."""
    V = jnp.asarray(V)
    w, v = V[..., :3], V[..., 3:]
    A, B, C = _exp_coefficients(w)
    R = jnp.eye(3, dtype=w.dtype) + A[..., None, None] * hat(w) + B[..., None, None] * _hat2(w)
    p = v + B[..., None] * cross(w, v) + C[..., None] * _hat2_apply(w, v)  # J_l(w) v
    return _compose(R, p)


def _hat2(w: Array) -> Array:
    """[w]^2 = w w^T - |w|^2 1 (..., 3, 3), elementwise (no matrix product)."""
    t2 = jnp.sum(w * w, -1)
    return w[..., :, None] * w[..., None, :] - t2[..., None, None] * jnp.eye(3, dtype=w.dtype)


def _hat2_apply(w: Array, v: Array) -> Array:
    """[w]^2 v = w (w . v) - |w|^2 v, (..., 3)."""
    return w * jnp.sum(w * v, -1, keepdims=True) - jnp.sum(w * w, -1, keepdims=True) * v


def _compose(R: Array, p: Array) -> Array:
    top = jnp.concatenate([R, p[..., None]], -1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], R.dtype), R.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], -2)


def log_so3(R: ArrayLike) -> Array:
    """Inverse of :func:`exp_so3` with angle in [0, pi]: (..., 3, 3) -> (..., 3).

    Near the identity a Taylor series keeps the gradient finite; near pi the axis is read off the
    symmetric part R + R^T = 2 cos t I + 2 (1 - cos t) a a^T, which stays well conditioned.
    """
    R = jnp.asarray(R)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos_t = jnp.clip(0.5 * (tr - 1.0), -1.0, 1.0)
    skew = vee(R)  # = sin(t) a
    s2 = jnp.sum(skew * skew, -1)
    # |skew| with a finite reverse-mode derivative at skew = 0 (R = I or angle pi): sqrt'(0) is
    # infinite and 0 * inf = NaN would leak through the unselected branch (double where).
    sin_t = jnp.where(s2 > 0, jnp.sqrt(jnp.where(s2 > 0, s2, 1.0)), 0.0)
    t = jnp.arctan2(sin_t, cos_t)

    # Regime 1, t small: t / sin t = 1 + t^2/6 + 7 t^4/360, with t^2 ~ 2 (1 - cos t) ~ |skew|^2.
    near_zero = sin_t < _SMALL
    factor_small = 1.0 + s2 / 6.0 + 7.0 * s2 * s2 / 360.0
    sin_safe = jnp.where(near_zero, 1.0, sin_t)
    factor = jnp.where(near_zero, factor_small, t / sin_safe)
    w_regular = factor[..., None] * skew

    # Regime 2, t near pi: sin t -> 0 loses the axis; use the column of (R + R^T)/2 - cos t I with
    # the largest diagonal entry, its sign fixed by the (small) skew part.
    near_pi = (cos_t < 0.0) & near_zero
    one_minus_c = jnp.where(near_pi, 1.0 - cos_t, 1.0)
    S = 0.5 * (R + jnp.swapaxes(R, -1, -2)) - cos_t[..., None, None] * jnp.eye(3, dtype=R.dtype)
    aa = S / one_minus_c[..., None, None]  # = a a^T
    diag = jnp.diagonal(aa, axis1=-2, axis2=-1)
    k = jnp.argmax(diag, -1)
    col = jnp.take_along_axis(aa, k[..., None, None].repeat(3, -1), -2)[..., 0, :]
    ck = jnp.take_along_axis(diag, k[..., None], -1)[..., 0]
    axis = col / jnp.sqrt(jnp.where(near_pi, jnp.maximum(ck, 1e-300), 1.0))[..., None]
    sign = jnp.sign(jnp.sum(axis * skew, -1))
    sign = jnp.where(sign == 0, 1.0, sign)
    w_pi = (sign * t)[..., None] * axis
    return jnp.where(near_pi[..., None], w_pi, w_regular)


def log(T: ArrayLike) -> Array:
    """Inverse of :func:`exp`: (..., 4, 4) -> twist (..., 6), rotation angle in [0, pi]."""
    T = jnp.asarray(T)
    R, p = T[..., :3, :3], T[..., :3, 3]
    w = log_so3(R)
    # v = J_l(w)^-1 p with J_l^-1 = I - [w]/2 + D [w]^2, D = (1 - t sin t / (2 (1 - cos t))) / t^2.
    small, t2, t = _safe_norm(w)
    half = 0.5 * t
    cot_half = jnp.cos(half) / jnp.where(small, 1.0, jnp.sin(half))
    D = jnp.where(small, 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, (1.0 - half * cot_half) / (t * t))
    v = p - 0.5 * cross(w, p) + D[..., None] * _hat2_apply(w, p)  # J_l(w)^-1 p
    return jnp.concatenate([w, v], -1)


def inverse(T: ArrayLike) -> Array:
    """T^-1 = (R^T, -R^T p): (..., 4, 4) -> (..., 4, 4)."""
    T = jnp.asarray(T)
    Rt = jnp.swapaxes(T[..., :3, :3], -1, -2)
    return _compose(Rt, -(Rt @ T[..., :3, 3:])[..., 0])


def Ad(T: ArrayLike) -> Array:
    """Adjoint Ad_T = [[R, 0], [[p] R, R]]: (..., 4, 4) -> (..., 6, 6); maps twists in the child
    frame to the parent frame."""
    T = jnp.asarray(T)
    R, p = T[..., :3, :3], T[..., :3, 3]
    z = jnp.zeros_like(R)
    return jnp.concatenate(
        [jnp.concatenate([R, z], -1), jnp.concatenate([_cross_columns(p, R), R], -1)], -2
    )


def Ad_inv(T: ArrayLike) -> Array:
    """Ad_{T^-1} = [[R^T, 0], [-R^T [p], R^T]] without forming T^-1."""
    T = jnp.asarray(T)
    Rt = jnp.swapaxes(T[..., :3, :3], -1, -2)
    p = T[..., :3, 3]
    z = jnp.zeros_like(Rt)
    return jnp.concatenate(
        # -R^T [p]: row i is p x (row i of R^T)
        [jnp.concatenate([Rt, z], -1), jnp.concatenate([cross(p[..., None, :], Rt), Rt], -1)], -2
    )


def Ad_apply(T: ArrayLike, V: ArrayLike) -> Array:
    """Ad_T V = (R w, p x R w + R v) for twists V = (w, v), without forming the 6 x 6 matrix:
    (..., 4, 4), (..., 6) -> (..., 6)."""
    T, V = jnp.asarray(T), jnp.asarray(V)
    R, p = T[..., :3, :3], T[..., :3, 3]
    w = _matvec(R, V[..., :3])
    return jnp.concatenate([w, cross(p, w) + _matvec(R, V[..., 3:])], -1)


def Ad_dual_inv_apply(T: ArrayLike, F: ArrayLike) -> Array:
    """Ad*_{T^-1} F = (R m + p x R f, R f) for wrenches F = (m, f) given in the frame T (wrenches
    map like twists' duals: F_parent = Ad*_{T^-1} F_child), (..., 4, 4), (..., 6) -> (..., 6)."""
    T, F = jnp.asarray(T), jnp.asarray(F)
    R, p = T[..., :3, :3], T[..., :3, 3]
    f = _matvec(R, F[..., 3:])
    return jnp.concatenate([_matvec(R, F[..., :3]) + cross(p, f), f], -1)


def small_matmul(A: ArrayLike, B: ArrayLike) -> Array:
    """A @ B for small matrices, (..., r, k) x (..., k, c) -> (..., r, c), as k broadcast
    products: under vmap XLA's CPU backend runs this one fused elementwise loop several times
    faster than a batched dot of 3 x 3 or 4 x 4 blocks."""
    A, B = jnp.asarray(A), jnp.asarray(B)
    return sum(A[..., :, k, None] * B[..., None, k, :] for k in range(A.shape[-1]))


def _matvec(A: Array, v: Array) -> Array:
    """A v for small matrices, (..., r, k) x (..., k) -> (..., r) (see :func:`small_matmul`)."""
    return small_matmul(A, v[..., None])[..., 0]


def compose(T_ab: ArrayLike, T_bc: ArrayLike) -> Array:
    """T_ac = T_ab T_bc for poses, as R_ab R_bc and R_ab p_bc + p_ab.

    Args:
      T_ab, T_bc: (..., 4, 4) poses; leading axes broadcast.
    Returns:
      (..., 4, 4) T_ac.
    """
    T_ab, T_bc = jnp.asarray(T_ab), jnp.asarray(T_bc)
    R_ab = T_ab[..., :3, :3]
    R = small_matmul(R_ab, T_bc[..., :3, :3])
    p = small_matmul(R_ab, T_bc[..., :3, 3:]) + T_ab[..., :3, 3:]
    last = jnp.broadcast_to(jnp.eye(4, dtype=R.dtype)[3:], R.shape[:-2] + (1, 4))
    return jnp.concatenate([jnp.concatenate([R, p], -1), last], -2)


def transform_inertia(T: ArrayLike, G: ArrayLike) -> Array:
    """Ad*_{T^-1} G Ad_{T^-1}: a generalized inertia G = [[I_o, [h]], [-[h], m 1]] given in the
    frame T, re-expressed in T's parent frame, by 3 x 3 algebra (I_o' = R I_o R^T - [R h][p] -
    [p][R h] - m [p]^2, h' = R h + m p), (..., 4, 4), (..., 6, 6) -> (..., 6, 6)."""
    T, G = jnp.asarray(T), jnp.asarray(G)
    R, p = T[..., :3, :3], T[..., :3, 3]
    Io, H, m = G[..., :3, :3], G[..., :3, 3:], G[..., 3:, 3:]  # m: m 1 (3 x 3)
    Rh = _matvec(R, vee(H))
    P, RH = hat(p), hat(Rh)
    mm = small_matmul
    I_w = mm(mm(R, Io), jnp.swapaxes(R, -1, -2)) - mm(RH, P) - mm(P, RH) - mm(mm(P, m), P)
    H_w = RH + mm(m, P)
    return jnp.concatenate(
        [jnp.concatenate([I_w, H_w], -1), jnp.concatenate([-H_w, m], -1)], -2
    )


def Ad_dual(T: ArrayLike) -> Array:
    """Ad*_T = (Ad_T)^T, acting on wrenches (m, f)."""
    return jnp.swapaxes(Ad(T), -1, -2)


def ad(V: ArrayLike) -> Array:
    """ad_V = [[[w], 0], [[v], [w]]]: (..., 6) -> (..., 6, 6); ad_V W is the Lie bracket [V, W]."""
    V = jnp.asarray(V)
    W, Vv = hat(V[..., :3]), hat(V[..., 3:])
    z = jnp.zeros_like(W)
    return jnp.concatenate([jnp.concatenate([W, z], -1), jnp.concatenate([Vv, W], -1)], -2)


def _cross_columns(w: Array, M: Array) -> Array:
    """w x M[:, j] for every column j: (..., 3), (..., 3, k) -> (..., 3, k)."""
    return cross(w[..., None], M, axis=-2)


def ad_dual_product(V: ArrayLike, M: ArrayLike) -> Array:
    """ad_V^T M = -[[w] M_w + [v] M_v; [w] M_v] (M = [M_w; M_v]) by cross products, without
    the 6 x 6 ad matrix: (..., 6), (..., 6, k) -> (..., 6, k)."""
    V, M = jnp.asarray(V), jnp.asarray(M)
    w, v, Mw, Mv = V[..., :3], V[..., 3:], M[..., :3, :], M[..., 3:, :]
    return -jnp.concatenate([_cross_columns(w, Mw) + _cross_columns(v, Mv), _cross_columns(w, Mv)], -2)


def ad_dual_apply(V: ArrayLike, F: ArrayLike) -> Array:
    """ad_V^T F = -(w x F_w + v x F_v, w x F_v) for (..., 6) twists V and wrenches F, without the
    6 x 6 ad matrix."""
    return ad_dual_product(V, jnp.asarray(F)[..., None])[..., 0]


def bracket(V: ArrayLike, W: ArrayLike) -> Array:
    """Lie bracket [V, W] = ad_V W = (w x w', w x v' + v x w') of (..., 6) twists (w, v), without
    forming the 6 x 6 ad matrix; broadcasts leading axes."""
    V, W = jnp.asarray(V), jnp.asarray(W)
    w, v, w2, v2 = V[..., :3], V[..., 3:], W[..., :3], W[..., 3:]
    return jnp.concatenate([cross(w, w2), cross(w, v2) + cross(v, w2)], -1)


def ad_dual(V: ArrayLike) -> Array:
    """ad*_V = (ad_V)^T, acting on wrenches."""
    return jnp.swapaxes(ad(V), -1, -2)


def spatial_inertia(mass: ArrayLike, com: ArrayLike, inertia_com: ArrayLike) -> Array:
    """Generalized inertia G = [[I_c - m [r]^2, m [r]], [-m [r], m 1]] of a body in its own frame
    (paper eq. [20]); com r (..., 3) and inertia_com I_c (..., 3, 3) about the COM with axes
    parallel to the frame."""
    m = jnp.asarray(mass)[..., None, None]
    r = hat(com)
    Ic = jnp.asarray(inertia_com)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=r.dtype), r.shape)
    return jnp.concatenate(
        [jnp.concatenate([Ic - m * (r @ r), m * r], -1), jnp.concatenate([-m * r, m * eye], -1)], -2
    )


# Every primitive is a jitted function (``cross`` above, with its static axis): a program that
# applies one to arrays of one shape many times (every link, every derivative pass) traces it
# once and holds it once in its StableHLO, as a called function that XLA inlines.
for _name in __all__:
    if _name != "cross":
        globals()[_name] = jax.jit(globals()[_name])
del _name
