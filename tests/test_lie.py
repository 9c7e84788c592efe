"""Tests for lie_opt.lie (lie.py): SE(3) against scipy's matrix exponential and logarithm, the
group and algebra identities, the generalized inertia, exp/log round trips and finite gradients
at and near the singular points (rotation angles 0 and pi)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

from lie_opt._src import lie as _lie

from tolerances import assert_close

lie = _lie  # every public primitive is a jitted function

# |w| below which lie.py switches to Taylor series (docs/spatial_algebra.md); lie.py keeps it in
# a private constant, so the tests restate it.
TAYLOR_SWITCH = 1e-3

# Rotation angles that exercise every branch: exactly zero, deep inside the Taylor region, on
# both sides of its threshold TAYLOR_SWITCH, moderate, and close to pi (log's second regime).
ANGLES = [0.0, 1e-12, 1e-8, 1e-5, 0.999e-3, 1.001e-3, 0.1, 1.0, 2.0, 3.0,
          np.pi - 1e-2, np.pi - 1.001e-3, np.pi - 0.999e-3, np.pi - 1e-5, np.pi - 1e-7]


def _unit(rng, size=3):
    u = rng.normal(size=size)
    return u / np.linalg.norm(u)


def _twist(rng, angle):
    """A random twist (w, v) with |w| = angle and |v| ~ 1."""
    return np.concatenate([angle * _unit(rng), rng.normal(size=3)])


def _frame(rng, angle=None):
    R = Rotation.random(random_state=rng).as_matrix() if angle is None else (
        Rotation.from_rotvec(angle * _unit(rng)).as_matrix()
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
    return T


def _se3_matrix(V):
    X = np.zeros((4, 4))
    w, v = V[:3], V[3:]
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = v
    return X


# --------------------------------------------------------------------------------------------
# hat / vee


def test_hat_is_the_cross_product_and_vee_inverts_it():
    rng = np.random.default_rng(0)
    for _ in range(20):
        w, x = rng.normal(size=3), rng.normal(size=3)
        W = np.asarray(lie.hat(w))
        assert_close(W, -W.T, "lie_identity", "hat is skew")
        assert_close(W @ x, np.cross(w, x), "lie_identity", "hat(w) x = w x x")
        assert_close(lie.vee(W), w, "lie_identity", "vee(hat(w))")
        V = rng.normal(size=6)
        assert_close(lie.twist_hat(V), _se3_matrix(V), "lie_identity", "twist_hat")
        assert_close(lie.twist_vee(lie.twist_hat(V)), V, "lie_identity", "twist_vee(twist_hat)")


def test_cross_is_the_cross_product_along_any_axis():
    """lie.cross against numpy's, along the last axis and along another one with broadcasting."""
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    assert_close(lie.cross(a, b), np.cross(a, b), "lie_identity", "cross, last axis")
    A, B = rng.normal(size=(2, 3, 1)), rng.normal(size=(2, 3, 5))
    assert_close(lie.cross(A, B, axis=1), np.cross(A, B, axis=1), "lie_identity", "axis 1")
    for a, b in [(np.ones(6), np.ones(6)), (np.ones((2, 3)), np.ones(3))]:
        with pytest.raises(ValueError, match="a, b: expected arrays of one rank with length 3"):
            lie.cross(a, b)


def test_vee_reads_the_skew_part():
    rng = np.random.default_rng(1)
    w, S = rng.normal(size=3), rng.normal(size=(3, 3))
    assert_close(lie.vee(np.asarray(lie.hat(w)) + S + S.T), w, "lie_identity", "vee ignores sym")


@jax.jit
def _all_primitives(V, T):
    twist_fns = ("exp", "ad", "ad_dual", "twist_hat")
    frame_fns = ("log", "inverse", "Ad", "Ad_inv", "Ad_dual")
    out = {name: getattr(_lie, name)(V) for name in twist_fns}
    out.update({name: getattr(_lie, name)(T) for name in frame_fns})
    return out


def test_primitives_broadcast_over_leading_axes():
    rng = np.random.default_rng(2)
    V = rng.normal(size=(4, 5, 6))
    T = np.asarray(lie.exp(V))
    assert T.shape == (4, 5, 4, 4)
    batched = _all_primitives(V, T)
    single = _all_primitives(V[2, 3], T[2, 3])
    for name, value in batched.items():
        assert_close(np.asarray(value)[2, 3], single[name], "lie_identity", name)


@pytest.mark.parametrize("shape", [(3,), (2, 3)])
def test_log_broadcasts_near_pi(shape):
    """Regression: log's angle-near-pi branch once broadcast (n,) against (n, 1), which raised
    for most batch shapes and, for a batch of three mixing angles near pi with others, silently
    returned wrong twists (error 0.44)."""
    rng = np.random.default_rng(3)
    angles = np.pi - rng.uniform(0, 5e-4, size=shape)
    angles.flat[1] = 1.0  # a member in the regular branch
    V = np.stack([_twist(rng, a) for a in angles.ravel()]).reshape(shape + (6,))
    assert_close(lie.log(lie.exp(V)), V, "lie_identity", f"batched log near pi {shape}")


# --------------------------------------------------------------------------------------------
# exp / log against scipy


@pytest.mark.parametrize("angle", ANGLES)
def test_exp_matches_scipy_expm(angle):
    rng = np.random.default_rng(10)
    for _ in range(5):
        V = _twist(rng, angle)
        ref = scipy.linalg.expm(_se3_matrix(V))
        assert_close(lie.exp(V), ref, "lie_vs_scipy", f"exp at |w| = {angle}")
        assert_close(lie.exp_so3(V[:3]), ref[:3, :3], "lie_vs_scipy", f"exp_so3 at {angle}")


@pytest.mark.parametrize("angle", ANGLES)
def test_log_matches_scipy_logm(angle):
    rng = np.random.default_rng(11)
    for _ in range(5):
        V = _twist(rng, angle)
        T = scipy.linalg.expm(_se3_matrix(V))
        ref = np.real(scipy.linalg.logm(T))
        key = "lie_vs_scipy_logm_near_pi" if np.pi - angle < 1e-4 else "lie_vs_scipy"
        assert_close(lie.log(T), lie.twist_vee(ref), key, f"log at |w| = {angle}")


@pytest.mark.parametrize("angle", ANGLES)
def test_log_inverts_exp_below_pi(angle):
    rng = np.random.default_rng(12)
    for _ in range(10):
        V = _twist(rng, angle)
        assert_close(lie.log(lie.exp(V)), V, "lie_identity", f"log(exp V) at |w| = {angle}")
        assert_close(lie.log_so3(lie.exp_so3(V[:3])), V[:3], "lie_identity", "log_so3(exp_so3)")


@pytest.mark.parametrize("angle", ANGLES + [np.pi, None])
def test_exp_inverts_log(angle):
    rng = np.random.default_rng(13)
    for _ in range(10):
        T = _frame(rng, angle)
        assert_close(lie.exp(lie.log(T)), T, "lie_identity", f"exp(log T) at angle {angle}")


def test_log_at_exactly_pi_returns_angle_pi():
    for axis in np.eye(3):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(np.pi * axis).as_matrix()
        w = np.asarray(lie.log(T))[:3]
        assert_close(np.linalg.norm(w), np.pi, "lie_identity", "|log| at pi")
        assert_close(np.abs(w), np.pi * axis, "lie_identity", "axis at pi")


def test_exp_of_pure_translation_and_pure_rotation():
    v = np.array([0.3, -1.2, 2.0])
    T = np.asarray(lie.exp(np.concatenate([np.zeros(3), v])))
    assert_close(T[:3, :3], np.eye(3), "lie_identity", "R of translation")
    assert_close(T[:3, 3], v, "lie_identity", "p of translation")
    T = np.asarray(lie.exp(np.array([0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0])))
    assert_close(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], "lie_identity", "Rz(pi/2)")


# --------------------------------------------------------------------------------------------
# group and algebra identities


def test_inverse_and_adjoint_of_products():
    rng = np.random.default_rng(20)
    for _ in range(20):
        T1, T2 = _frame(rng), _frame(rng)
        assert_close(lie.inverse(T1), np.linalg.inv(T1), "lie_identity", "inverse")
        assert_close(lie.Ad(T1 @ T2), lie.Ad(T1) @ lie.Ad(T2), "lie_identity", "Ad_{T1 T2}")
        assert_close(lie.Ad_inv(T1), np.linalg.inv(lie.Ad(T1)), "lie_identity", "Ad_inv = Ad^-1")
        assert_close(lie.Ad_inv(T1), lie.Ad(lie.inverse(T1)), "lie_identity", "Ad_inv = Ad(T^-1)")


def test_compose_and_small_matmul_are_the_matrix_products():
    rng = np.random.default_rng(21)
    T1 = np.stack([_frame(rng) for _ in range(6)]).reshape(2, 3, 4, 4)
    T2 = np.stack([_frame(rng) for _ in range(6)]).reshape(2, 3, 4, 4)
    assert_close(lie.compose(T1, T2), T1 @ T2, "lie_identity", "compose")
    assert_close(lie.compose(np.eye(4), T2), T2, "lie_identity", "compose with the identity")
    assert_close(lie.compose(T1, np.eye(4)), T1, "lie_identity", "compose, the identity on the right")
    A, B = rng.normal(size=(2, 3, 5, 4)), rng.normal(size=(2, 3, 4, 6))
    assert_close(lie.small_matmul(A, B), A @ B, "lie_identity", "small_matmul")
    assert_close(lie.small_matmul(A, B[0, 0]), A @ B[0, 0], "lie_identity", "small_matmul broadcast")


def test_adjoint_maps_twists_by_conjugation():
    """[Ad_T V] = T [V] T^-1 and exp(Ad_T V) = T exp(V) T^-1: Ad is the right operator."""
    rng = np.random.default_rng(21)
    for _ in range(20):
        T, V = _frame(rng), rng.normal(size=6)
        Tinv = np.linalg.inv(T)
        AdV = np.asarray(lie.Ad(T)) @ V
        assert_close(lie.twist_hat(AdV), T @ _se3_matrix(V) @ Tinv, "lie_identity", "[Ad_T V]")
        assert_close(lie.exp(AdV), T @ np.asarray(lie.exp(V)) @ Tinv, "lie_identity", "exp(Ad V)")


def test_small_adjoint_is_the_lie_bracket():
    rng = np.random.default_rng(22)
    for _ in range(20):
        V, W, T = rng.normal(size=6), rng.normal(size=6), _frame(rng)
        adV_W = np.asarray(lie.ad(V)) @ W
        bracket = _se3_matrix(V) @ _se3_matrix(W) - _se3_matrix(W) @ _se3_matrix(V)
        assert_close(lie.twist_hat(adV_W), bracket, "lie_identity", "ad_V W = [V, W]")
        assert_close(adV_W, -np.asarray(lie.ad(W)) @ V, "lie_identity", "ad_V W = -ad_W V")
        AdT = np.asarray(lie.Ad(T))
        assert_close(
            AdT @ np.asarray(lie.ad(V)) @ np.linalg.inv(AdT),
            lie.ad(AdT @ V),
            "lie_identity",
            "Ad_T ad_V Ad_T^-1 = ad_{Ad_T V}",
        )


def test_duals_are_transposes():
    rng = np.random.default_rng(23)
    for _ in range(10):
        T, V = _frame(rng), rng.normal(size=6)
        assert_close(lie.Ad_dual(T), np.asarray(lie.Ad(T)).T, "lie_identity", "Ad_dual")
        assert_close(lie.ad_dual(V), np.asarray(lie.ad(V)).T, "lie_identity", "ad_dual")
        # ad_V^T M by cross products, for a batch of V and M of k columns (k = 1, 6).
        for k in (1, 6):
            Vs, M = rng.normal(size=(3, 6)), rng.normal(size=(3, 6, k))
            expected = np.swapaxes(np.asarray(lie.ad(Vs)), -1, -2) @ M
            assert_close(lie.ad_dual_product(Vs, M), expected, "lie_identity", f"ad_V^T M, k = {k}")
        # Power is frame independent: <Ad*_T F, V> = <F, Ad_T V>.
        F = rng.normal(size=6)
        assert_close(lie.ad_dual_apply(V, F), np.asarray(lie.ad(V)).T @ F, "lie_identity", "ad_V^T F")
        assert_close(
            (np.asarray(lie.Ad_dual(T)) @ F) @ V, F @ (np.asarray(lie.Ad(T)) @ V),
            "lie_identity", "power pairing",
        )


# --------------------------------------------------------------------------------------------
# generalized inertia


def _random_body(rng):
    m = rng.uniform(0.1, 5.0)
    r = rng.normal(size=3) * 0.5
    # Principal moments obeying the triangle inequality: those of a random solid box.
    a, b, c = rng.uniform(0.05, 1.0, size=3)
    d = m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    R = Rotation.random(random_state=rng).as_matrix()
    return m, r, R @ np.diag(d) @ R.T


def test_spatial_inertia_symmetric_positive_definite():
    rng = np.random.default_rng(30)
    for _ in range(20):
        G = np.asarray(lie.spatial_inertia(*_random_body(rng)))
        assert_close(G, G.T, "lie_identity", "G symmetric")
        assert np.linalg.eigvalsh(G)[0] > 0, "G positive definite"


def test_kinetic_energy_matches_com_formula():
    """1/2 V^T G V = 1/2 m |v + w x r|^2 + 1/2 w^T I_c w (velocity of the COM, spin about it)."""
    rng = np.random.default_rng(31)
    for _ in range(20):
        m, r, Ic = _random_body(rng)
        V = rng.normal(size=6)
        w, v = V[:3], V[3:]
        G = np.asarray(lie.spatial_inertia(m, r, Ic))
        v_com = v + np.cross(w, r)
        ref = 0.5 * m * v_com @ v_com + 0.5 * w @ Ic @ w
        assert_close(0.5 * V @ G @ V, ref, "lie_identity", "kinetic energy")


def test_spatial_inertia_transforms_by_coadjoint():
    """Moving the frame by T: G' = Ad_T^T G Ad_T equals the inertia built from the moved COM."""
    rng = np.random.default_rng(32)
    for _ in range(10):
        m, r, Ic = _random_body(rng)
        T = _frame(rng)  # T = T_old_new
        R, p = T[:3, :3], T[:3, 3]
        G_old = np.asarray(lie.spatial_inertia(m, r, Ic))
        G_new = np.asarray(lie.spatial_inertia(m, R.T @ (r - p), R.T @ Ic @ R))
        AdT = np.asarray(lie.Ad(T))
        assert_close(AdT.T @ G_old @ AdT, G_new, "lie_identity", "inertia change of frame")


def test_structured_actions_equal_the_6x6_products():
    """Ad_apply, Ad_dual_inv_apply and transform_inertia (3 x 3 algebra) against Ad_T V,
    Ad*_{T^-1} F = Ad_inv(T)^T F and Ad_inv(T)^T G Ad_inv(T); batched over a leading axis."""
    rng = np.random.default_rng(33)
    T = np.stack([_frame(rng) for _ in range(8)])
    G = np.stack([np.asarray(lie.spatial_inertia(*_random_body(rng))) for _ in range(8)])
    V = rng.normal(size=(8, 6))
    Ad, Adi = np.asarray(lie.Ad(T)), np.asarray(lie.Ad_inv(T))
    assert_close(lie.Ad_apply(T, V), np.einsum("nij,nj->ni", Ad, V), "lie_identity", "Ad_apply")
    assert_close(lie.Ad_dual_inv_apply(T, V), np.einsum("nji,nj->ni", Adi, V), "lie_identity",
                 "Ad_dual_inv_apply")
    assert_close(lie.transform_inertia(T, G), np.swapaxes(Adi, -1, -2) @ G @ Adi, "lie_identity",
                 "transform_inertia")


# --------------------------------------------------------------------------------------------
# gradients at the singular points


def _central_jacobian(f, x, h):
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, -1)


def _se3_basis():
    return np.stack([_se3_matrix(e) for e in np.eye(6)], -1)  # (4, 4, 6)


_dexp_fwd = jax.jit(jax.jacfwd(_lie.exp))
_dexp_so3 = jax.jit(jax.jacfwd(_lie.exp_so3))


def _log_exp(x):
    return _lie.log(_lie.exp(x))


def _log_right(x, T):
    """log(T exp(x)): its Jacobian at x = 0 is the right-trivialized derivative of log at T."""
    return _lie.log(T @ _lie.exp(x))


_dlog_exp_fwd = jax.jit(jax.jacfwd(_log_exp))
_dlog_exp_rev = jax.jit(jax.jacrev(_log_exp))
_dlog_right_fwd = jax.jit(jax.jacfwd(_log_right))
_log_right_j = jax.jit(_log_right)


def test_exp_gradient_finite_and_exact_at_zero():
    """d exp(V)/dV at V = 0 is the se(3) basis (forward and reverse mode); the hessian of a
    scalar of exp is finite there."""
    z = jnp.zeros(6)
    J = np.asarray(_dexp_fwd(z))
    assert np.all(np.isfinite(J))
    assert_close(J, _se3_basis(), "lie_identity", "jacfwd(exp)(0)")
    C = np.random.default_rng(40).normal(size=(4, 4))

    def scalar(V):
        return jnp.sum(C * _lie.exp(V))

    g = jax.jit(jax.grad(scalar))(z)
    assert_close(g, np.einsum("ij,ijk->k", C, _se3_basis()), "lie_identity", "grad at 0")
    H = jax.jit(jax.hessian(scalar))(z)
    assert np.all(np.isfinite(np.asarray(H)))
    assert np.all(np.isfinite(np.asarray(_dexp_so3(jnp.zeros(3)))))


@pytest.mark.parametrize("angle", [1e-8, 0.999e-3, 1.001e-3, 0.5])
def test_exp_gradient_matches_finite_differences(angle):
    rng = np.random.default_rng(41)
    V = _twist(rng, angle)
    J = np.asarray(_dexp_fwd(jnp.asarray(V)))
    assert_close(J, _central_jacobian(lie.exp, V, 1e-6), "finite_difference", f"exp at {angle}")


def test_exp_jacobian_continuous_across_taylor_threshold():
    """The Taylor branch and the closed form agree (value and Jacobian) where they meet."""
    rng = np.random.default_rng(42)
    u, v = _unit(rng), rng.normal(size=3)
    # A few ulps either side, so that the true function changes by ~1e-19 only.
    lo, hi = (np.concatenate([TAYLOR_SWITCH * f * u, v]) for f in (1 - 1e-14, 1 + 1e-14))
    assert (np.sum(lo[:3] ** 2) < TAYLOR_SWITCH**2) != (np.sum(hi[:3] ** 2) < TAYLOR_SWITCH**2)
    assert_close(lie.exp(lo), lie.exp(hi), "lie_identity", "exp across threshold")
    assert_close(_dexp_fwd(lo), _dexp_fwd(hi), "lie_taylor_switch", "jacobian across threshold")


def test_log_gradient_finite_and_exact_at_identity():
    """At T = I (the value of every satisfied loop-closure residual): d log(exp x)/dx = 1,
    finite in forward AND reverse mode, and the gradient of |log T|^2 with respect to the matrix
    entries is finite (regression: reverse mode was NaN through |skew| = 0)."""
    z = jnp.zeros(6)
    for jac in (_dlog_exp_fwd, _dlog_exp_rev):
        J = np.asarray(jac(z))
        assert np.all(np.isfinite(J))
        assert_close(J, np.eye(6), "lie_identity", "d log(exp x)/dx at 0")
    g = np.asarray(jax.jit(jax.grad(lambda T: jnp.sum(_lie.log(T) ** 2)))(jnp.eye(4)))
    assert np.all(np.isfinite(g))
    assert_close(g, np.zeros((4, 4)), "lie_identity", "grad |log T|^2 at I")


@pytest.mark.parametrize(
    "angle", [0.0, 1e-8, 1e-5, 0.999e-3, 1.0, np.pi - 1e-2, np.pi - 0.999e-3, np.pi - 1e-5]
)
def test_log_gradient_matches_finite_differences(angle):
    """Jacobian of x -> log(T exp(x)) at x = 0 against central differences, for T at rotation
    angles near 0 and near pi; also d log(exp V)/dV = 1 in forward and reverse mode."""
    rng = np.random.default_rng(43)
    V = jnp.asarray(_twist(rng, angle))
    T = lie.exp(V)
    z = jnp.zeros(6)
    J = np.asarray(_dlog_right_fwd(z, T))
    assert np.all(np.isfinite(J))
    # Step small enough to stay on one side of pi (log jumps there), large for rounding.
    h = min(1e-6, (np.pi - angle) / 10)
    fd = _central_jacobian(lambda x: _log_right_j(x, T), np.zeros(6), h)
    assert_close(J, fd, "finite_difference", f"dlog at {angle}")
    for jac in (_dlog_exp_fwd, _dlog_exp_rev):
        assert_close(jac(V), np.eye(6), "finite_difference", f"d log(exp V)/dV at {angle}")


# --------------------------------------------------------------------------------------------
# round trips near the singular points


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-4, np.pi - 1e-7, np.pi - 1e-4])
def test_exp_log_roundtrip_and_finite_gradients(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    V = jnp.concatenate([angle * axis, jnp.array([0.2, -0.1, 0.4])])
    T = lie.exp(V)
    assert_close(lie.exp(lie.log(T)), T, "lie_identity", f"exp(log T) at angle {angle}")
    J_exp = jax.jacfwd(lie.exp)(V)
    J_log = jax.jacfwd(lie.log)(T)
    assert np.all(np.isfinite(J_exp)) and np.all(np.isfinite(J_log))
